"""Compiled kernels (numba) of the association: one frame's people matched across cameras, and 3D
person clusters linked over frames. The algorithm is described in :mod:`mvbench.people`.

Inputs are undistorted normalised coordinates (``x/z, y/z``), so the kernels need only the
pinhole geometry: ``R [C, 3, 3]``, ``t [C, 3]`` (world → camera, mm), camera centres and one focal
length per camera (px) to turn normalised distances into pixels.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench._numba import OPT
from mvbench.triangulation._kernels._undistort import undistort1


@nb.njit(parallel=True, **OPT)
def prepare_detections(kp, gate, intr, dist, xn, w):
    """Gate and undistort detections with the full OpenCV model
    (:func:`mvbench.triangulation._kernels._undistort.undistort1`).

    Args:
        kp: ``[C, N, 3]`` x px, y px, confidence (float32 or float64; NaN where missing).
        gate: a joint with lower confidence takes no part; intr ``[C, 5]`` fx fy cx cy skew;
            dist ``[C, 8]``.
        xn: out ``[C, N, 2]`` undistorted normalised coordinates (0 where not used).
        w: out ``[C, N]`` the confidence where used, else 0.
    """
    C, N = kp.shape[0], kp.shape[1]
    for i in nb.prange(C * N):
        c, n = i // N, i % N
        x, y = 0.0, 0.0
        conf = np.float64(kp[c, n, 2])
        u, v = np.float64(kp[c, n, 0]), np.float64(kp[c, n, 1])
        use = conf >= gate and np.isfinite(u) and np.isfinite(v)
        if use:
            y0 = (v - intr[c, 3]) / intr[c, 1]
            x0 = (u - intr[c, 2] - intr[c, 4] * y0) / intr[c, 0]
            x, y = undistort1(x0, y0, dist[c])
            use = np.isfinite(x) and np.isfinite(y)
        xn[c, n, 0], xn[c, n, 1] = (x, y) if use else (0.0, 0.0)
        w[c, n] = conf if use else 0.0


KEEP = 0.75  # the share of a comparison's joints averaged: the best 3 in 4 (a few outliers drop out)


@nb.njit(**OPT)
def _trimmed_mean(buf, k):
    """Mean of the smallest ``⌈KEEP · k⌉`` of ``buf[:k]`` (sorted in place; ``k ≥ 1``)."""
    for i in range(1, k):  # insertion sort: at most ~20 values
        v = buf[i]
        j = i - 1
        while j >= 0 and buf[j] > v:
            buf[j + 1] = buf[j]
            j -= 1
        buf[j + 1] = v
    m = max(1, int(np.ceil(KEEP * k)))
    s = 0.0
    for i in range(m):
        s += buf[i]
    return s / m


@nb.njit(**OPT)
def _epipolar_px(xa, ya, xb, yb, E, fa, fb):
    """Symmetric epipolar distance (px) of a correspondence: the mean of the distance of b's point
    to the line of a's in b's image and the other way round (``x_bᵀ E x_a = 0``)."""
    l0 = E[0, 0] * xa + E[0, 1] * ya + E[0, 2]
    l1 = E[1, 0] * xa + E[1, 1] * ya + E[1, 2]
    l2 = E[2, 0] * xa + E[2, 1] * ya + E[2, 2]
    r = xb * l0 + yb * l1 + l2
    m0 = E[0, 0] * xb + E[1, 0] * yb + E[2, 0]
    m1 = E[0, 1] * xb + E[1, 1] * yb + E[2, 1]
    da = abs(r) / max(np.sqrt(m0 * m0 + m1 * m1), 1e-300) * fa
    db = abs(r) / max(np.sqrt(l0 * l0 + l1 * l1), 1e-300) * fb
    return 0.5 * (da + db)


@nb.njit(**OPT)
def _triangulate_cluster(xn, w, t, member_cam, member_slot, n_members, Rt, centers, out):
    """Per joint, the least-squares point nearest to the members' rays (weighted by confidence):
    ``out [A, 3]`` world mm, NaN where fewer than two rays or near-parallel ones."""
    A = out.shape[0]
    for j in range(A):
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        b0 = b1 = b2 = 0.0
        rays = 0
        for m in range(n_members):
            c, p = member_cam[m], member_slot[m]
            wj = w[c, t, p, j]
            if not wj > 0.0:
                continue
            x, y = xn[c, t, p, j, 0], xn[c, t, p, j, 1]
            d0 = Rt[c, 0, 0] * x + Rt[c, 0, 1] * y + Rt[c, 0, 2]
            d1 = Rt[c, 1, 0] * x + Rt[c, 1, 1] * y + Rt[c, 1, 2]
            d2 = Rt[c, 2, 0] * x + Rt[c, 2, 1] * y + Rt[c, 2, 2]
            inv = 1.0 / np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            d0 *= inv
            d1 *= inv
            d2 *= inv
            # (I - d dᵀ), weighted
            m00, m01, m02 = wj * (1.0 - d0 * d0), -wj * d0 * d1, -wj * d0 * d2
            m11, m12, m22 = wj * (1.0 - d1 * d1), -wj * d1 * d2, wj * (1.0 - d2 * d2)
            o0, o1, o2 = centers[c, 0], centers[c, 1], centers[c, 2]
            a00 += m00
            a01 += m01
            a02 += m02
            a11 += m11
            a12 += m12
            a22 += m22
            b0 += m00 * o0 + m01 * o1 + m02 * o2
            b1 += m01 * o0 + m11 * o1 + m12 * o2
            b2 += m02 * o0 + m12 * o1 + m22 * o2
            rays += 1
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        tr = a00 + a11 + a22
        if rays < 2 or not abs(det) > 1e-9 * tr * tr * tr:
            out[j, 0] = out[j, 1] = out[j, 2] = np.nan
            continue
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        out[j, 0] = (c00 * b0 + c01 * b1 + c02 * b2) / det
        out[j, 1] = (c01 * b0 + c11 * b1 + c12 * b2) / det
        out[j, 2] = (c02 * b0 + c12 * b1 + c22 * b2) / det


@nb.njit(**OPT)
def _reprojection_px(X, xn, w, t, c, p, R, tv, focal, cap, buf):
    """Trimmed mean (:func:`_trimmed_mean`) over the joints of detection ``(c, p)`` of
    ``min(error px, cap)`` against the 3D joints ``X [A, 3]`` (a joint behind the camera counts
    ``cap``); ``cap`` when no joint is shared. ``buf``: scratch of ``A``."""
    A = X.shape[0]
    k = 0
    for j in range(A):
        if not w[c, t, p, j] > 0.0 or not np.isfinite(X[j, 0]):
            continue
        z = R[c, 2, 0] * X[j, 0] + R[c, 2, 1] * X[j, 1] + R[c, 2, 2] * X[j, 2] + tv[c, 2]
        e = cap
        if z > 1e-6:
            u = (R[c, 0, 0] * X[j, 0] + R[c, 0, 1] * X[j, 1] + R[c, 0, 2] * X[j, 2] + tv[c, 0]) / z
            v = (R[c, 1, 0] * X[j, 0] + R[c, 1, 1] * X[j, 1] + R[c, 1, 2] * X[j, 2] + tv[c, 1]) / z
            du, dv = u - xn[c, t, p, j, 0], v - xn[c, t, p, j, 1]
            e = min(focal[c] * np.sqrt(du * du + dv * dv), cap)
        buf[k] = e
        k += 1
    return _trimmed_mean(buf, k) if k else cap


@nb.njit(**OPT)
def _associate_frame(
    t,
    xn,
    w,
    R,
    tv,
    Rt,
    centers,
    focal,
    E,
    tau,
    cap,
    min_joints,
    min_shared,
    node_cluster,
    points,
    n_members,
    reproj,
):
    C, _, P, A = w.shape
    N = C * P
    K = points.shape[1]
    valid = np.zeros(N, np.bool_)
    for c in range(C):
        for p in range(P):
            k = 0
            for j in range(A):
                if w[c, t, p, j] > 0.0:
                    k += 1
            valid[c * P + p] = k >= min_joints
    # pairwise costs between detections of different cameras
    buf = np.empty(A)
    cost = np.full((N, N), np.inf)
    n_edges = 0
    for a in range(C):
        for b in range(a + 1, C):
            for p in range(P):
                na = a * P + p
                if not valid[na]:
                    continue
                for q in range(P):
                    nb_ = b * P + q
                    if not valid[nb_]:
                        continue
                    k = 0
                    for j in range(A):
                        if w[a, t, p, j] > 0.0 and w[b, t, q, j] > 0.0:
                            d = _epipolar_px(
                                xn[a, t, p, j, 0],
                                xn[a, t, p, j, 1],
                                xn[b, t, q, j, 0],
                                xn[b, t, q, j, 1],
                                E[a, b],
                                focal[a],
                                focal[b],
                            )
                            buf[k] = min(d, cap)
                            k += 1
                    if k >= min_shared:
                        cost[na, nb_] = cost[nb_, na] = _trimmed_mean(buf, k)
                        if cost[na, nb_] < tau:
                            n_edges += 1
    # greedy agglomeration: cheapest edges first, a merge only between clusters with no camera in
    # common whose detections agree on average (mean of their known pairwise costs below tau)
    e_cost = np.empty(n_edges)
    e_a = np.empty(n_edges, np.int64)
    e_b = np.empty(n_edges, np.int64)
    i = 0
    for na in range(N):
        for nb_ in range(na + 1, N):
            if cost[na, nb_] < tau:
                e_cost[i], e_a[i], e_b[i] = cost[na, nb_], na, nb_
                i += 1
    order = np.argsort(e_cost, kind="mergesort")
    label = np.arange(N)
    for i in order:
        la, lb = label[e_a[i]], label[e_b[i]]
        if la == lb:
            continue
        conflict = False
        s = 0.0
        k = 0
        for m in range(N):
            if label[m] != la:
                continue
            for m2 in range(N):
                if label[m2] != lb:
                    continue
                if m // P == m2 // P:
                    conflict = True
                elif np.isfinite(cost[m, m2]):
                    s += cost[m, m2]
                    k += 1
        if conflict or k == 0 or not s / k < tau:
            continue
        for m in range(N):
            if label[m] == lb:
                label[m] = la
    # clusters of two or more detections, then each checked against its own 3D point
    cl_of = np.full(N, -1, np.int64)
    member_cam = np.empty((K, C), np.int64)
    member_slot = np.empty((K, C), np.int64)
    count = np.zeros(K, np.int64)
    n_cl = 0
    for root in range(N):
        size = 0
        for m in range(N):
            if label[m] == root and valid[m]:
                size += 1
        if size < 2 or n_cl >= K:
            continue
        for m in range(N):
            if label[m] == root and valid[m]:
                member_cam[n_cl, count[n_cl]] = m // P
                member_slot[n_cl, count[n_cl]] = m % P
                count[n_cl] += 1
                cl_of[m] = n_cl
        n_cl += 1
    X = np.empty((A, 3))
    err = np.empty(C)
    for k in range(n_cl):
        # drop the worst member while it disagrees with the others' point (never below two)
        while True:
            _triangulate_cluster(xn, w, t, member_cam[k], member_slot[k], count[k], Rt, centers, X)
            worst, worst_e = -1, -1.0
            for m in range(count[k]):
                err[m] = _reprojection_px(
                    X, xn, w, t, member_cam[k, m], member_slot[k, m], R, tv, focal, cap, buf
                )
                if err[m] > worst_e:
                    worst, worst_e = m, err[m]
            if count[k] <= 2 or not worst_e > tau:
                break
            cl_of[member_cam[k, worst] * P + member_slot[k, worst]] = -1
            member_cam[k, worst] = member_cam[k, count[k] - 1]
            member_slot[k, worst] = member_slot[k, count[k] - 1]
            count[k] -= 1
        points[t, k] = X
    # a detection left alone joins the cluster whose point it reprojects best onto, if within tau
    for n in range(N):
        if not valid[n] or cl_of[n] >= 0:
            continue
        c, p = n // P, n % P
        best, best_e = -1, tau
        for k in range(n_cl):
            taken = False
            for m in range(count[k]):
                if member_cam[k, m] == c:
                    taken = True
            if taken:
                continue
            e = _reprojection_px(points[t, k], xn, w, t, c, p, R, tv, focal, cap, buf)
            if e < best_e:
                best, best_e = k, e
        if best >= 0:
            member_cam[best, count[best]] = c
            member_slot[best, count[best]] = p
            count[best] += 1
            cl_of[n] = best
            _triangulate_cluster(xn, w, t, member_cam[best], member_slot[best], count[best], Rt, centers, X)
            points[t, best] = X
    for k in range(n_cl):
        s = 0.0
        for m in range(count[k]):
            s += _reprojection_px(
                points[t, k], xn, w, t, member_cam[k, m], member_slot[k, m], R, tv, focal, cap, buf
            )
        n_members[t, k] = count[k]
        reproj[t, k] = s / count[k]
    for n in range(N):
        node_cluster[t, n // P, n % P] = cl_of[n]


@nb.njit(parallel=True, **OPT)
def associate_frames(
    xn, w, R, tv, centers, focal, E, tau, cap, min_joints, min_shared, node_cluster, points, n_members, reproj
):
    """Every frame's association (frames in parallel).

    Args:
        xn: ``[C, T, P, A, 2]`` undistorted normalised coordinates (anything where ``w`` is 0).
        w: ``[C, T, P, A]`` confidence of each detection used, 0 where not usable.
        R, tv: ``[C, 3, 3]``, ``[C, 3]`` world → camera (mm); centers ``[C, 3]``; focal ``[C]`` px.
        E: ``[C, C, 3, 3]`` essential matrices, ``x_bᵀ E[a, b] x_a = 0`` for ``a < b``.
        tau: px, the agreement a pair, a merge and a member must show; cap: px, one joint's most.
        min_joints: joints a detection needs to take part; min_shared: joints a pair must share.
        node_cluster: out ``[T, C, P]`` int64, each detection's cluster in its frame (−1: none).
        points: out ``[T, K, A, 3]`` each cluster's 3D joints (world mm, NaN where unknown).
        n_members, reproj: out ``[T, K]`` detections per cluster (0: no cluster) and their mean
            capped reprojection error, px.
    """
    T = w.shape[1]
    Rt = np.empty_like(R)
    for c in range(R.shape[0]):
        Rt[c] = R[c].T
    for t in nb.prange(T):
        n_members[t] = 0
        reproj[t] = np.nan
        points[t] = np.nan
        _associate_frame(
            t,
            xn,
            w,
            R,
            tv,
            Rt,
            centers,
            focal,
            E,
            tau,
            cap,
            min_joints,
            min_shared,
            node_cluster,
            points,
            n_members,
            reproj,
        )


@nb.njit(**OPT)
def link_tracks(points, n_members, log_size, times, gate_mm, speed_mm_s, max_gap_s, size_tol, track_of):
    """Link each frame's 3D clusters to tracks: greedy assignment, cheapest first, of a cluster to a
    live track (seen within ``max_gap_s``) by the mean distance of their shared joints (the
    track's last position per joint), gated at ``gate_mm + speed_mm_s · gap`` and, where both
    sizes are known, ``|Δ log size| ≤ size_tol``; a cluster left over starts a track.

    Args:
        points: ``[T, K, A, 3]`` world mm; n_members ``[T, K]`` (< 2: no cluster);
            log_size ``[T, K]`` (NaN: unknown); times ``[T]`` s.
        track_of: out ``[T, K]`` int64 track ids (0, 1, … in order of appearance; −1: no cluster).

    Returns:
        The number of tracks.
    """
    T, K, A, _ = points.shape
    S = 4 * K + 4
    slot_id = np.full(S, -1, np.int64)
    slot_pose = np.full((S, A, 3), np.nan)
    slot_time = np.zeros(S)
    slot_ls = np.zeros(S)
    slot_nls = np.zeros(S)
    cost = np.empty((K, S))
    next_id = 0
    for t in range(T):
        track_of[t] = -1
        for s in range(S):
            if slot_id[s] >= 0 and times[t] - slot_time[s] > max_gap_s:
                slot_id[s] = -1
        for k in range(K):
            for s in range(S):
                cost[k, s] = np.inf
                if n_members[t, k] < 2 or slot_id[s] < 0:
                    continue
                if np.isfinite(log_size[t, k]) and slot_nls[s] > 0:
                    if abs(log_size[t, k] - slot_ls[s] / slot_nls[s]) > size_tol:
                        continue
                d = 0.0
                n = 0
                for j in range(A):
                    if np.isfinite(points[t, k, j, 0]) and np.isfinite(slot_pose[s, j, 0]):
                        dx = points[t, k, j, 0] - slot_pose[s, j, 0]
                        dy = points[t, k, j, 1] - slot_pose[s, j, 1]
                        dz = points[t, k, j, 2] - slot_pose[s, j, 2]
                        d += np.sqrt(dx * dx + dy * dy + dz * dz)
                        n += 1
                if n >= 3 and d / n < gate_mm + speed_mm_s * (times[t] - slot_time[s]):
                    cost[k, s] = d / n
        while True:
            bk, bs, bc = -1, -1, np.inf
            for k in range(K):
                for s in range(S):
                    if cost[k, s] < bc:
                        bk, bs, bc = k, s, cost[k, s]
            if bk < 0:
                break
            track_of[t, bk] = slot_id[bs]
            _update_slot(points, log_size, t, bk, bs, times, slot_pose, slot_time, slot_ls, slot_nls)
            for s in range(S):
                cost[bk, s] = np.inf
            for k in range(K):
                cost[k, bs] = np.inf
        for k in range(K):
            if n_members[t, k] < 2 or track_of[t, k] >= 0:
                continue
            free = -1
            oldest = 0
            for s in range(S):
                if slot_id[s] < 0:
                    free = s
                    break
                if slot_time[s] < slot_time[oldest]:
                    oldest = s
            if free < 0:
                free = oldest
            slot_id[free] = next_id
            slot_pose[free] = np.nan
            slot_ls[free] = 0.0
            slot_nls[free] = 0.0
            track_of[t, k] = next_id
            next_id += 1
            _update_slot(points, log_size, t, k, free, times, slot_pose, slot_time, slot_ls, slot_nls)
    return next_id


@nb.njit(**OPT)
def _update_slot(points, log_size, t, k, s, times, slot_pose, slot_time, slot_ls, slot_nls):
    A = points.shape[2]
    for j in range(A):
        if np.isfinite(points[t, k, j, 0]):
            slot_pose[s, j, 0] = points[t, k, j, 0]
            slot_pose[s, j, 1] = points[t, k, j, 1]
            slot_pose[s, j, 2] = points[t, k, j, 2]
    slot_time[s] = times[t]
    if np.isfinite(log_size[t, k]):
        slot_ls[s] += log_size[t, k]
        slot_nls[s] += 1.0
