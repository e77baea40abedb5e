"""The published robust triangulation (DESIGN §6) and mvbench's pixel-space refinement, batched.

Published method, per point: every camera pair with both detections usable is triangulated; the
geometric median of the pair points (Weiszfeld, started at their centroid, ≤ 100 iterations,
stopping once a step is < 1e-2 mm) is the robust centre; a pair's weight is ``exp(−e²/σ²)`` with
``e`` the distance (mm) of its point from the centre; a camera's weight is the median of the
weights of its valid pairs; a final weighted DLT over all cameras uses those weights.

All of it runs on ``[K pairs, N points]`` arrays (a loop over the ≤ 28 pairs is not needed: the
pair systems are sums of per-camera normal equations). Weiszfeld freezes each point once it has
converged, exactly as a per-point loop would, and only iterates the still-active points; it runs in
float32 (≈ 1e-4 mm resolution, far below its 1e-2 mm tolerance, and the median only enters through
weights with σ = 150 mm), everything else in float64.
"""

from __future__ import annotations

import itertools

import numpy as np

from mvbench.triangulation._linear import NormalEquations, solve_sym3, weighted_solve

WEISZFELD_MAX_ITER = 100
WEISZFELD_TOL_MM = 1e-2
_WEISZFELD_EPS = 1e-12  # floor on distances (scaled units) so a centre on a data point is finite


def camera_pairs(C: int) -> np.ndarray:
    """``[K, 2]`` all camera index pairs ``(a, b)``, ``a < b``, in lexicographic order."""
    return np.array(list(itertools.combinations(range(C), 2)), dtype=np.int64).reshape(-1, 2)


def pair_points(ne: NormalEquations, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two-view DLT of every pair for every point.

    Returns:
        ``(X [3, K, N] scaled frame, valid [K, N])``; a pair is valid where both detections are
        usable and the system is not singular (its X is NaN otherwise).
    """
    ia, ib = pairs[:, 0], pairs[:, 1]
    X = solve_sym3(ne.G[:, ia] + ne.G[:, ib], ne.g[:, ia] + ne.g[:, ib])
    valid = ne.usable[ia] & ne.usable[ib] & np.isfinite(X[0])
    return X, valid


def geometric_median(X: np.ndarray, valid: np.ndarray, tol: float, max_iter: int = WEISZFELD_MAX_ITER):
    """Weiszfeld's geometric median of each point's valid pair points.

    Args:
        X: ``[3, K, N]`` candidate points (any finite values where invalid).
        valid: ``[K, N]`` which candidates count.
        tol: stop a point once its step is below this (same units as X).
        max_iter: iteration cap.

    Returns:
        ``[3, N]`` medians; NaN where no candidate is valid.
    """
    m = valid.astype(np.float64)
    Xz = np.where(valid, X, 0.0)
    n = m.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = Xz.sum(axis=1) / n  # centroid start; NaN where n == 0
    # iterate on a compacted copy of the still-active points; re-compact when it has shrunk enough
    idx = np.flatnonzero(n > 1)  # one candidate: the centroid is the median
    # float32 is ample here: the median only sets weights exp(−e²/σ²) with σ ≫ the 1e-2 mm tolerance
    (x0, x1, x2), ma = Xz[:, :, idx].astype(np.float32), m[:, idx].astype(np.float32)
    y0, y1, y2 = y[:, idx].astype(np.float32)
    live = np.ones(idx.size, dtype=bool)
    tol2 = tol * tol
    for _ in range(max_iter):
        if not live.any():
            break
        d0, d1, d2 = x0 - y0, x1 - y1, x2 - y2
        inv = ma / np.maximum(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2), _WEISZFELD_EPS)
        norm = inv.sum(axis=0)
        # y_new − y = Σ inv·(x − y) / Σ inv
        s0, s1, s2 = (d0 * inv).sum(0) / norm, (d1 * inv).sum(0) / norm, (d2 * inv).sum(0) / norm
        s0, s1, s2 = s0 * live, s1 * live, s2 * live  # converged points stay frozen, as in a per-point loop
        y0, y1, y2 = y0 + s0, y1 + s1, y2 + s2
        live &= (s0 * s0 + s1 * s1 + s2 * s2) >= tol2
        if live.sum() < 0.6 * live.size:
            y[:, idx] = y0, y1, y2
            idx, x0, x1, x2, ma = idx[live], x0[:, live], x1[:, live], x2[:, live], ma[:, live]
            y0, y1, y2 = y0[live], y1[live], y2[live]
            live = np.ones(idx.size, dtype=bool)
    y[:, idx] = y0, y1, y2
    return y


def masked_median(values: np.ndarray, valid: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Median over ``axis`` of the valid entries (mean of the two middle ones for even counts).

    Returns:
        ``(median, count)``; the median is NaN where ``count == 0``.
    """
    v = np.sort(np.where(valid, values, np.inf), axis=axis)
    n = valid.sum(axis=axis)
    lo = np.expand_dims(np.maximum(n - 1, 0) // 2, axis)
    hi = np.expand_dims(n // 2, axis)
    hi = np.minimum(hi, v.shape[axis] - 1)
    med = 0.5 * (np.take_along_axis(v, lo, axis) + np.take_along_axis(v, hi, axis))
    med = np.squeeze(med, axis)
    return np.where(n > 0, med, np.nan), n


def robust_weights(ne: NormalEquations, sigma_mm: float) -> np.ndarray:
    """Per-camera weights of the published method.

    Returns:
        ``[C, N]`` weights in [0, 1]; 0 where the detection is unusable or no pair of that camera
        is valid.
    """
    C, N = ne.usable.shape
    pairs = camera_pairs(C)
    X, valid = pair_points(ne, pairs)
    centre = geometric_median(X, valid, tol=WEISZFELD_TOL_MM / ne.scale)
    e_mm = np.sqrt(np.sum((X - centre[:, None]) ** 2, axis=0)) * ne.scale
    with np.errstate(invalid="ignore"):
        wk = np.exp(-((e_mm / sigma_mm) ** 2))
    # for each camera, the K rows that involve it (C − 1 of them)
    of_cam = np.array([[k for k, (a, b) in enumerate(pairs) if c in (a, b)] for c in range(C)], dtype=np.int64)
    if of_cam.size == 0:
        return np.zeros((C, N))
    med, n = masked_median(wk.T[:, of_cam], valid.T[:, of_cam], axis=-1)  # [N, C]
    return np.where((n.T > 0) & ne.usable, med.T, 0.0)


def refine_pixel(ne: NormalEquations, X: np.ndarray, w: np.ndarray, project, px: np.ndarray,
                 sigma_px: float, iters: int, min_weight: float = 1e-3):
    """Re-weight each detection by ``exp(−e_px²/σ_px²)`` of its reprojection error and re-solve.

    Args:
        ne: normal equations; X: ``[3, N]`` current points (scaled frame); w: ``[C, N]`` weights.
        project: callable ``[N, 3]`` world mm → ``[C, N, 2]`` distorted pixels.
        px: ``[C, N, 2]`` the detections, pixels.
        sigma_px: pixel scale of the re-weighting.
        iters: number of re-weighting rounds.
        min_weight: a point keeps its previous estimate (and weights) when fewer than two cameras
            would keep a weight ≥ this — the refinement never turns a solved point into NaN.

    Returns:
        ``(X [3, N], w [C, N])``.
    """
    for _ in range(iters):
        with np.errstate(invalid="ignore"):
            e = np.sqrt(np.sum((project(ne.to_world(X)) - px) ** 2, axis=-1))
            w_new = np.where(ne.usable & np.isfinite(e), np.exp(-((e / sigma_px) ** 2)), 0.0)
        X_new = weighted_solve(ne, w_new)
        ok = (np.sum(w_new >= min_weight, axis=0) >= 2) & np.isfinite(X_new[0])
        X = np.where(ok, X_new, X)
        w = np.where(ok, w_new, w)
    return X, w
