"""Initial camera poses from boards seen by several cameras at the same frame.

Each camera's board poses come from PnP; every frame seen by cameras i and j gives one estimate
of their relative pose. Cameras form a graph weighted by shared frames; a maximum spanning tree
from the root chains every camera in, even those that never share a view with the root.
"""

from __future__ import annotations

import cv2
import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

from mvbench.rotations import matrix_to_rotvec


def board_poses(
    obj: np.ndarray, corners: np.ndarray, K: np.ndarray, dist: np.ndarray, fisheye: bool = False
) -> tuple[Float[np.ndarray, "F 3 3"], Float[np.ndarray, "F 3"], Bool[np.ndarray, " F"]]:
    """Board → camera pose of every view by PnP (IPPE, then Levenberg–Marquardt refinement).

    Args:
        obj: ``[N, 3]`` board points, mm. corners: ``[F, N, 2]`` px (NaN = missing).
        K, dist, fisheye: the camera's intrinsics (fisheye corners are undistorted first and the
            pose solved in normalised coordinates).

    Returns:
        ``(R [F, 3, 3], t [F, 3], ok [F])``; rows with ``ok`` False are NaN.
    """
    F = corners.shape[0]
    if fisheye:
        from mvbench.camera import Camera

        cam = Camera("pnp", (0, 0), K, dist, np.eye(3), np.zeros(3), fisheye=True)
        corners = cam.undistort(corners)
        K, dist = np.eye(3), np.zeros(5)
    R = np.full((F, 3, 3), np.nan)
    t = np.full((F, 3), np.nan)
    ok = np.zeros(F, bool)
    for f in range(F):
        m = np.isfinite(corners[f, :, 0])
        if m.sum() < 4:
            continue
        good, rv, tv = cv2.solvePnP(obj[m], corners[f, m], K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not good:
            continue
        rv, tv = cv2.solvePnPRefineLM(obj[m], corners[f, m], K, dist, rv, tv)
        R[f], t[f], ok[f] = cv2.Rodrigues(rv)[0], tv.ravel(), tv.ravel()[2] > 0
    return R, t, ok


def _pose_distances(Rs: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """``[F, F]`` distances between candidate poses: rotation degrees + translation cm."""
    rel = np.einsum("aji,bjk->abik", Rs, Rs)
    ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    return ang + np.linalg.norm(ts[:, None] - ts[None], axis=-1) / 10.0


def _medoid_pose(Rs: np.ndarray, ts: np.ndarray):
    """The candidate pose closest to all others (rotation degrees + translation cm): robust to
    the occasional flipped PnP solution."""
    k = int(np.argmin(np.median(_pose_distances(Rs, ts), axis=1)))
    return Rs[k], ts[k]


def _spread(Ri: np.ndarray, ti: np.ndarray, Rj: np.ndarray, tj: np.ndarray) -> float:
    """How much the relative pose of two cameras varies over the frames both saw the board in: the
    median distance (degrees + cm) of each frame's estimate from their medoid (inf: under 3 frames)."""
    if len(Ri) < 3:
        return np.inf
    Rs = np.einsum("fik,fjk->fij", Ri, Rj)
    ts = ti - np.einsum("fij,fj->fi", Rs, tj)
    d = _pose_distances(Rs, ts)
    return float(np.median(d[int(np.argmin(np.median(d, axis=1)))]))


def choose_sides(
    R_cb: np.ndarray,
    t_cb: np.ndarray,
    ok: np.ndarray,
    R_alt: np.ndarray,
    t_alt: np.ndarray,
    ok_alt: np.ndarray,
) -> Bool[np.ndarray, " C"]:
    """Which cameras see the board from its other side, for boards whose pattern cannot say
    (a checkerboard seen from behind looks like the front of the board flipped over): for each
    camera, the labelling of its corners (as detected, or the other side's) under which its
    pose relative to the cameras already placed stays the same from frame to frame. Camera 0 keeps
    its labelling; cameras are placed in order of the frames they share with those placed.

    Args:
        R_cb, t_cb, ok: ``[C, F, ...]`` board poses of the corners as detected;
        R_alt, t_alt, ok_alt: the same for the other side's labelling.

    Returns:
        ``[C]`` bool: use the other side's labelling.
    """
    C = ok.shape[0]
    flip = np.zeros(C, bool)
    placed = [0]
    todo = set(range(1, C))
    while todo:
        shared = {c: max(((ok[c] | ok_alt[c]) & ok[p]).sum() for p in placed) for c in todo}
        c = max(shared, key=shared.get)
        if shared[c] < 3:
            break  # the rest share too little with the cameras placed: left as detected
        scores = []
        for R, t, o in ((R_cb[c], t_cb[c], ok[c]), (R_alt[c], t_alt[c], ok_alt[c])):
            vals = []
            for p in placed:
                Rp, tp, op = (R_alt[p], t_alt[p], ok_alt[p]) if flip[p] else (R_cb[p], t_cb[p], ok[p])
                both = o & op
                vals.append(_spread(R[both], t[both], Rp[both], tp[both]))
            scores.append(min(vals))
        flip[c] = scores[1] < 0.5 * scores[0]  # the other side only when clearly more consistent
        placed.append(c)
        todo.discard(c)
    return flip


def relative_poses(
    R_cb: np.ndarray, t_cb: np.ndarray, ok: np.ndarray
) -> tuple[Int[np.ndarray, "C C"], Float[np.ndarray, "C C 3 3"], Float[np.ndarray, "C C 3"]]:
    """Pairwise relative poses (camera j → camera i) from shared views.

    Args:
        R_cb, t_cb: ``[C, F, 3, 3]``, ``[C, F, 3]`` board → camera poses. ok: ``[C, F]``.

    Returns:
        ``(count [C, C], R_ij [C, C, 3, 3], t_ij [C, C, 3])`` with ``X_i = R_ij X_j + t_ij``.
    """
    C = ok.shape[0]
    count = (ok[:, None] & ok[None]).sum(-1)
    R_ij = np.tile(np.eye(3), (C, C, 1, 1))
    t_ij = np.zeros((C, C, 3))
    for i in range(C):
        for j in range(C):
            if i == j or count[i, j] == 0:
                continue
            fr = np.where(ok[i] & ok[j])[0]
            Rs = np.einsum("fik,fjk->fij", R_cb[i, fr], R_cb[j, fr])  # R_i R_j^T
            ts = t_cb[i, fr] - np.einsum("fij,fj->fi", Rs, t_cb[j, fr])
            R_ij[i, j], t_ij[i, j] = _medoid_pose(Rs, ts)
    return count, R_ij, t_ij


def chain_cameras(
    count: np.ndarray, R_ij: np.ndarray, t_ij: np.ndarray, root: int = 0
) -> tuple[Float[np.ndarray, "C 3 3"], Float[np.ndarray, "C 3"], Int[np.ndarray, " C"]]:
    """Camera poses in the root camera's frame along a maximum spanning tree of shared views.

    Returns:
        ``(R [C, 3, 3], t [C, 3], components)``: world (= root camera) → camera; ``components``
        ``[C]`` labels; cameras outside the root's component keep NaN poses.
    """
    C = count.shape[0]
    w = np.where(count > 0, count.max() + 1 - count, 0).astype(float)
    tree = minimum_spanning_tree(csr_matrix(w))
    tree = tree + tree.T
    _, labels = connected_components(csr_matrix(count > 0), directed=False)
    R = np.full((C, 3, 3), np.nan)
    t = np.full((C, 3), np.nan)
    R[root], t[root] = np.eye(3), np.zeros(3)
    order, pred = breadth_first_order(tree, root, directed=False)
    for c in order[1:]:
        p = pred[c]
        # X_c = R_cp X_p + t_cp, X_p = R_p X_w + t_p
        R[c] = R_ij[c, p] @ R[p]
        t[c] = R_ij[c, p] @ t[p] + t_ij[c, p]
    return R, t, labels


def initial_board_world(
    R_cw: Float[np.ndarray, "C 3 3"],
    t_cw: Float[np.ndarray, "C 3"],
    R_cb: Float[np.ndarray, "C F 3 3"],
    t_cb: Float[np.ndarray, "C F 3"],
    ok: Bool[np.ndarray, "C F"],
    n_pts: Int[np.ndarray, "C F"],
) -> tuple[Float[np.ndarray, "F 3"], Float[np.ndarray, "F 3"], Bool[np.ndarray, " F"]]:
    """World pose of the board at every frame from the camera that sees most of it.

    Args:
        R_cw, t_cw: ``[C, 3, 3]``, ``[C, 3]`` world → camera. R_cb, t_cb, ok: per-view board poses.
        n_pts: ``[C, F]`` corners per view.

    Returns:
        ``(rvec [F, 3], t [F, 3], seen [F])`` board → world.
    """
    score = np.where(ok & np.isfinite(R_cw[:, None, 0, 0]), n_pts, -1)
    best = np.argmax(score, axis=0)
    F = ok.shape[1]
    fr = np.arange(F)
    seen = score[best, fr] > 0
    Rc, tc = R_cw[best], t_cw[best]
    Rb = np.einsum("fji,fjk->fik", Rc, np.nan_to_num(R_cb[best, fr]))  # R_c^T R_cb
    tb = np.einsum("fji,fj->fi", Rc, np.nan_to_num(t_cb[best, fr]) - tc)
    Rb[~seen] = np.eye(3)
    tb[~seen] = 0.0
    return matrix_to_rotvec(Rb), tb, seen
