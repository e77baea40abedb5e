"""Optional temporal reference: robust, confidence-weighted smoothing and gap filling per joint.

Never the default (the published protocol is per frame). Each joint's x, y and z trajectory is a
Whittaker smoother — the penalised least squares ``Σ_t w_t (y_t − z_t)² + λ Σ_t (Δ²z_t)²`` on the
frame grid, a discrete cubic smoothing spline — with weights ``w_t`` = the triangulation's 3D
confidence (0 where the point is missing, so gaps are bridged by the spline) times robust Huber
weights of the residuals, re-estimated for ``iters`` rounds (scale = 1.4826 · MAD of the joint's
residual distances, floored at ``floor_mm``). The strength is a physical cutoff frequency: ``λ`` is
chosen so that the smoother's gain ``1 / (1 + λ (2 − 2 cos ω)²)`` is ½ at ``cutoff_hz``. Gaps longer
than ``max_gap_s`` stay NaN.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

HUBER_K = 2.0  # residuals beyond 2 robust σ are down-weighted (Huber)


MAX_GAP_S = 0.5  # the longest gap filled by default, s


def whittaker_lambda(cutoff_hz: float, fps: float) -> float:
    """``λ`` of the second-difference Whittaker smoother with its half-gain at ``cutoff_hz`` for
    samples ``fps`` apart (per second)."""
    w = 2.0 * np.pi * min(cutoff_hz / fps, 0.5)
    return 1.0 / (2.0 - 2.0 * np.cos(w)) ** 2


def _gap_mask(valid: np.ndarray, max_gap: int) -> np.ndarray:
    """``[T, J]`` True where a missing frame lies in a gap of at most ``max_gap`` frames between two
    valid frames (those are filled), or where the frame is valid."""
    T = valid.shape[0]
    idx = np.arange(T)[:, None]
    last = np.maximum.accumulate(np.where(valid, idx, -1), axis=0)  # last valid frame at or before t
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(valid, idx, T), axis=0), axis=0), axis=0)
    inside = (last >= 0) & (nxt < T)
    return valid | (inside & (nxt - last - 1 <= max_gap))


def smooth_trajectories(
    points: Float[np.ndarray, "frames joints 3"],
    confidence: Float[np.ndarray, "frames joints"],
    fps: float,
    cutoff_hz: float = 6.0,
    max_gap_s: float = MAX_GAP_S,
    iters: int = 3,
    floor_mm: float = 1.0,
) -> Float[np.ndarray, "frames joints 3"]:
    """Robust confidence-weighted smoothing and gap filling of ``points [T, J, 3]`` (mm, frames
    ``1/fps`` s apart; NaN where missing) with weights ``confidence [T, J]`` (NaN → 0).

    Returns:
        ``[T, J, 3]`` smoothed points; NaN in gaps longer than ``max_gap_s`` and outside the first
        and last valid frame of a joint.
    """
    from scipy.linalg import solveh_banded

    P = np.asarray(points, dtype=np.float64)
    T, J, _ = P.shape
    valid = np.isfinite(P).all(-1)
    w0 = np.where(valid, np.nan_to_num(np.asarray(confidence, dtype=np.float64), nan=0.0), 0.0)
    keep = _gap_mask(valid, int(round(max_gap_s * fps)))
    out = np.full_like(P, np.nan)
    if T < 3:
        return np.where(valid[..., None], P, np.nan)
    lam = whittaker_lambda(cutoff_hz, fps)
    # λ·DᵀD (D the second difference) as upper banded rows [3, T]: diagonals 0, 1, 2
    d0 = np.full(T, 6.0)
    d0[[0, -1]] = 1.0
    d0[[1, -2]] = 5.0
    d1 = np.full(T - 1, -4.0)
    d1[[0, -1]] = -2.0
    d2 = np.ones(T - 2)
    Y = np.nan_to_num(P)
    w = w0.copy()
    for _ in range(max(1, iters)):
        Z = np.empty_like(Y)
        for j in range(J):  # J banded solves of length T (each vectorised over the frames and x, y, z)
            if not valid[:, j].any():
                Z[:, j] = np.nan
                continue
            ab = np.zeros((3, T))
            ab[2] = lam * d0 + w[:, j] + 1e-12
            ab[1, 1:] = lam * d1
            ab[0, 2:] = lam * d2
            Z[:, j] = solveh_banded(ab, w[:, j, None] * Y[:, j])
        r = np.linalg.norm(Y - Z, axis=-1)
        with np.errstate(all="ignore"):
            med = np.array([np.median(r[valid[:, j], j]) if valid[:, j].any() else 0.0 for j in range(J)])
        s = np.maximum(1.4826 * med, floor_mm) * HUBER_K
        w = w0 * np.minimum(1.0, s[None, :] / np.maximum(r, 1e-12))
    out[keep] = Z[keep]
    return out
