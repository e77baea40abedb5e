"""The refinement: pixel re-weighting rounds from a solved point, and the signed reprojection
residuals the adaptive pixel scale is estimated from."""

from __future__ import annotations


import numba as nb
import numpy as np

from mvbench._numba import INLINE, OPT
from mvbench.triangulation._kernels._solve import solve_block
from mvbench.triangulation._kernels._undistort import distort, to_pixels
from mvbench.triangulation._kernels._weights import EXP32_F, EXP32_I, F32_INV_FACTORIAL, exp_nonpos

MIN_REFINE_WEIGHT = 1e-3


@nb.njit(**INLINE)
def _reprojection_args(Xf, puf, pvf, R, t, intr, dist, isp, bu, bv, nb_, arg):
    """float32 ``arg[:nb_] = −e²·isp``, ``e`` the pixel distance of the projection of ``Xf [3, B]``
    (scaled frame) through one camera (full distortion model) from its detection ``puf, pvf`` less
    the camera's bias ``(bu, bv)`` (detection − projection; 0 for a plain reprojection error)."""
    r00, r01, r02 = np.float32(R[0, 0]), np.float32(R[0, 1]), np.float32(R[0, 2])
    r10, r11, r12 = np.float32(R[1, 0]), np.float32(R[1, 1]), np.float32(R[1, 2])
    r20, r21, r22 = np.float32(R[2, 0]), np.float32(R[2, 1]), np.float32(R[2, 2])
    t0, t1, t2 = np.float32(t[0]), np.float32(t[1]), np.float32(t[2])
    fx, fy, cx, cy, sk = (
        np.float32(intr[0]),
        np.float32(intr[1]),
        np.float32(intr[2]),
        np.float32(intr[3]),
        np.float32(intr[4]),
    )
    k1, k2, p1, p2 = np.float32(dist[0]), np.float32(dist[1]), np.float32(dist[2]), np.float32(dist[3])
    k3, k4, k5, k6 = np.float32(dist[4]), np.float32(dist[5]), np.float32(dist[6]), np.float32(dist[7])
    one = np.float32(1.0)
    for j in range(nb_):  # vectorised projection
        X0, X1, X2 = Xf[0, j], Xf[1, j], Xf[2, j]
        iz = one / (r20 * X0 + r21 * X1 + r22 * X2 + t2)
        x = (r00 * X0 + r01 * X1 + r02 * X2 + t0) * iz
        y = (r10 * X0 + r11 * X1 + r12 * X2 + t1) * iz
        xd, yd = distort(x, y, k1, k2, p1, p2, k3, k4, k5, k6, True, one)
        u, v = to_pixels(xd, yd, fx, fy, cx, cy, sk)
        du = u - puf[j] + bu
        dv = v - pvf[j] + bv
        arg[j] = -(du * du + dv * dv) * isp


@nb.njit(**INLINE)
def _stored_args(res0, c, n0, nb_, bu, bv, isp, arg):
    """What :func:`_reprojection_args` gives, from the signed residuals ``res0 [2, C, N]``
    (detection − projection, float32 of a float64 projection) the first pass stored for the
    block's points ``n0 …`` (the adaptive refinement's first round starts from those points)."""
    for j in range(nb_):
        du = res0[0, c, n0 + j] - bu
        dv = res0[1, c, n0 + j] - bv
        arg[j] = -(du * du + dv * dv) * isp


@nb.njit(**OPT)
def refine_block(G, m, pu, pv, rig, inv_sp2, iters, nb_, X, w, w0, homog, scratch, res0, n0):
    """Pixel-space refinement: ``iters`` rounds of re-weighting every usable detection by
    ``exp(−e_px²/σ_c²)`` of its reprojection error less the camera's bias (full distortion model;
    ``inv_sp2 [C, 3]`` = 1/σ_c², bias x, bias y px per camera), times the base weights ``w0 [C, B]``
    (the published ones for the adaptive refinement, 1 for a fixed σ_px), and re-solving (float64,
    as :func:`mvbench.triangulation._kernels._solve.solve_block`);
    a point keeps its previous ``X``/``w`` when fewer than two cameras keep a weight ≥ 1e-3 or the
    new solve is singular (so it never turns a solved point into NaN).

    The weights alone are computed in float32 (twice the SIMD width): the projection of the
    scaled-frame point and the residual are good to ~2e-4 px, which moves a weight by < 1e-4
    relative at e = 10 px (the exp: :func:`mvbench.triangulation._kernels._weights.exp_nonpos`). Where
    ``res0 [2, C, N]`` holds the residuals of the starting points ``X`` (the adaptive refinement's
    first pass stored them; ``[2, C, 0]``: none), the first round takes them instead of projecting
    ``X`` again (points ``n0 …`` of the batch; a point the first pass left NaN keeps its zero
    base weights ``w0``, so it stays as it is). ``scratch``:
    ``(Y, wn, S, wmax, F, M4)`` with ``F [2C + 3 + C + C, B]`` float32 (pixels, point, arguments,
    weights)."""
    Y, wn, S, wmax, F, M4 = scratch
    R, ts, intr, dist = rig.R, rig.ts, rig.intr, rig.dist
    C = m.shape[0]
    puf, pvf, Xf, arg, wf = (
        F[:C],
        F[C : 2 * C],
        F[2 * C : 2 * C + 3],
        F[2 * C + 3 : 3 * C + 3],
        F[3 * C + 3 : 4 * C + 3],
    )
    for c in range(C):
        for j in range(nb_):
            puf[c, j] = np.float32(pu[c, j])
            pvf[c, j] = np.float32(pv[c, j])
    for it in range(iters):
        stored = (it == 0) & (res0.shape[2] > 0)
        if not stored:
            for j in range(nb_):
                Xf[0, j], Xf[1, j], Xf[2, j] = np.float32(X[0, j]), np.float32(X[1, j]), np.float32(X[2, j])
        for c in range(C):
            if stored:
                _stored_args(
                    res0,
                    c,
                    n0,
                    nb_,
                    np.float32(inv_sp2[c, 1]),
                    np.float32(inv_sp2[c, 2]),
                    np.float32(inv_sp2[c, 0]),
                    arg[c],
                )
            else:
                _reprojection_args(
                    Xf,
                    puf[c],
                    pvf[c],
                    R[c],
                    ts[c],
                    intr[c],
                    dist[c],
                    np.float32(inv_sp2[c, 0]),
                    np.float32(inv_sp2[c, 1]),
                    np.float32(inv_sp2[c, 2]),
                    nb_,
                    arg[c],
                )
            ac = arg[c]  # overwritten by exp_nonpos (its scratch)
            exp_nonpos(ac, wf[c], nb_, ac, ac.view(np.int32), EXP32_F, EXP32_I, F32_INV_FACTORIAL)
            for j in range(nb_):
                q = np.float64(wf[c, j])
                qw = q * w0[c, j]  # before the select (VECTORISE_NOTE)
                wn[c, j] = qw if (m[c, j] > 0) & (q == q) else 0.0
        solve_block(G, wn, m, nb_, Y, S, wmax, rig, homog, M4)
        for j in range(nb_):
            wmax[j] = 0.0  # now: the number of detections keeping a weight ≥ MIN_REFINE_WEIGHT
        for c in range(C):
            for j in range(nb_):
                wmax[j] += 1.0 if wn[c, j] >= MIN_REFINE_WEIGHT else 0.0
        for j in range(nb_):
            keep = (
                (wmax[j] >= 2) & (abs(Y[0, j]) < np.inf) & (abs(Y[1, j]) < np.inf) & (abs(Y[2, j]) < np.inf)
            )
            wmax[j] = 1.0 if keep else 0.0
            X[0, j] = Y[0, j] if keep else X[0, j]
            X[1, j] = Y[1, j] if keep else X[1, j]
            X[2, j] = Y[2, j] if keep else X[2, j]
        for c in range(C):
            for j in range(nb_):
                w[c, j] = wn[c, j] if wmax[j] > 0 else w[c, j]


@nb.njit(**OPT)
def residual_block(X, pu, pv, m, rig, n0, nb_, res_out, T):
    """Signed reprojection residuals (detection − projection, px, float64 projection through the
    full distortion model) of the block's scaled-frame points ``X [3, B]`` into
    ``res_out [2, C, N]`` (float32; NaN where the detection is unusable or the point NaN) — what the
    adaptive refinement's per-camera scale is estimated from. The projection goes into the
    scratch ``T [≥ 2, B]`` first: written straight into ``res_out`` the loop did not vectorise
    (the stage measured ~6× slower)."""
    C = m.shape[0]
    R, ts, intr, dist = rig.R, rig.ts, rig.intr, rig.dist
    nan32 = np.float32(np.nan)
    for c in range(C):
        r00, r01, r02, r10, r11, r12 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2], R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22, t0, t1, t2 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2], ts[c, 0], ts[c, 1], ts[c, 2]
        fx, fy, cx, cy, sk = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4]
        k1, k2, p1, p2, k3, k4, k5, k6 = (
            dist[c, 0],
            dist[c, 1],
            dist[c, 2],
            dist[c, 3],
            dist[c, 4],
            dist[c, 5],
            dist[c, 6],
            dist[c, 7],
        )
        for j in range(nb_):  # vectorised projection
            X0, X1, X2 = X[0, j], X[1, j], X[2, j]
            iz = 1.0 / (r20 * X0 + r21 * X1 + r22 * X2 + t2)
            x = (r00 * X0 + r01 * X1 + r02 * X2 + t0) * iz
            y = (r10 * X0 + r11 * X1 + r12 * X2 + t1) * iz
            u, v = to_pixels(*distort(x, y, k1, k2, p1, p2, k3, k4, k5, k6), fx, fy, cx, cy, sk)
            T[0, j] = pu[c, j] - u
            T[1, j] = pv[c, j] - v
        for j in range(nb_):
            ok = m[c, j] > 0
            r0, r1 = np.float32(T[0, j]), np.float32(T[1, j])  # before the selects (VECTORISE_NOTE)
            res_out[0, c, n0 + j] = r0 if ok else nan32
            res_out[1, c, n0 + j] = r1 if ok else nan32
