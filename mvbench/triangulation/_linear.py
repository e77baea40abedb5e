"""Batched linear triangulation: per-camera normal equations and closed-form 3×3 solves.

The DLT used throughout is the *inhomogeneous* linear least-squares form: each usable detection
(x, y) in undistorted normalised coordinates contributes the two rows ``x·P₃ − P₁`` and
``y·P₃ − P₂`` of ``P = [R | t]`` acting on ``[X; 1]``, each row multiplied by the detection's weight
``w`` (so the normal matrix carries ``w²``), and the 3D point minimises the weighted sum of squared
rows. Unlike the homogeneous SVD form this does not depend on how the world is parameterised, so
it can be solved in a centred, scaled frame (float64) where a noise-free configuration is recovered
to ~1e-9 mm, and a per-point ``np.linalg.lstsq`` reference gives the same answer.

Arrays keep the component axis first and the point axis last (``[6, C, N]`` for the six unique
entries of the symmetric 3×3 normal matrix, ``[3, C, N]`` for the right-hand side) so every
operation is an elementwise sweep over contiguous point arrays — no per-point Python loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np

# order of the six unique entries of a symmetric 3×3 matrix
_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_DET_RTOL = 1e-12  # det / trace³ below this → singular (e.g. one camera, or parallel rays)


@dataclasses.dataclass
class NormalEquations:
    """Per-camera normal equations of every point, in the rig's scaled frame.

    Attributes:
        G: ``[6, C, N]`` unique entries of each camera's 3×3 normal matrix (zero where unusable).
        g: ``[3, C, N]`` each camera's right-hand side (zero where unusable).
        usable: ``[C, N]`` bool, detection finite and kept by the confidence gate.
        center: ``[3]`` world origin of the scaled frame, mm.
        scale: mm per unit of the scaled frame.
    """

    G: np.ndarray
    g: np.ndarray
    usable: np.ndarray
    center: np.ndarray
    scale: float

    def to_world(self, X: np.ndarray) -> np.ndarray:
        """``[3, ...]`` scaled-frame points → ``[..., 3]`` world mm."""
        return np.moveaxis(X, 0, -1) * self.scale + self.center


def scaled_frame(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre/scale of a well-conditioned frame and each camera's ``[R | t']`` in it.

    World ``X = center + scale·X'``; the camera map becomes ``R X' + (R center + t)/scale`` up to the
    uniform factor ``scale`` (which does not change the least-squares solution).

    Args:
        R: ``[C, 3, 3]`` world → camera rotations.
        t: ``[C, 3]`` translations, mm.

    Returns:
        ``(center [3] mm, scale mm, t_scaled [C, 3])``.
    """
    centers = -np.einsum("cji,cj->ci", R, t)
    center = centers.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((centers - center) ** 2, axis=-1))))
    scale = scale if scale > 1e-9 else 1.0
    t_scaled = (np.einsum("cij,j->ci", R, center) + t) / scale
    return center, scale, t_scaled


def normal_equations(xy: np.ndarray, usable: np.ndarray, R: np.ndarray, t: np.ndarray) -> NormalEquations:
    """Build each camera's normal equations for every point.

    Args:
        xy: ``[C, N, 2]`` undistorted normalised image coordinates (NaN allowed where unusable).
        usable: ``[C, N]`` bool mask of detections to use.
        R: ``[C, 3, 3]`` rotations; t: ``[C, 3]`` translations, mm.

    Returns:
        :class:`NormalEquations` (unusable detections contribute exact zeros).
    """
    center, scale, ts = scaled_frame(R, t)
    x = np.where(usable, xy[..., 0], 0.0)
    y = np.where(usable, xy[..., 1], 0.0)
    # rows a·X' = b with a = x·R₃ − R₁, b = t₁ − x·t₃ (and the same for y with R₂, t₂)
    a1 = x[None] * R[:, 2, :].T[:, :, None] - R[:, 0, :].T[:, :, None]  # [3, C, N]
    a2 = y[None] * R[:, 2, :].T[:, :, None] - R[:, 1, :].T[:, :, None]
    b1 = ts[:, 0][:, None] - x * ts[:, 2][:, None]  # [C, N]
    b2 = ts[:, 1][:, None] - y * ts[:, 2][:, None]
    m = usable.astype(np.float64)
    G = np.stack([(a1[i] * a1[j] + a2[i] * a2[j]) * m for i, j in _SYM])
    g = np.stack([(a1[i] * b1 + a2[i] * b2) * m for i in range(3)])
    return NormalEquations(G, g, usable, center, scale)


def solve_sym3(G: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Solve symmetric 3×3 systems in closed form (adjugate), batched.

    Args:
        G: ``[6, ...]`` unique entries (00, 01, 02, 11, 12, 22).
        g: ``[3, ...]`` right-hand sides.

    Returns:
        ``[3, ...]`` solutions; NaN where the system is singular (``det/trace³ < 1e-12``), e.g.
        fewer than two cameras or parallel rays.
    """
    a, b, c, d, e, f = G
    A00 = d * f - e * e
    A01 = c * e - b * f
    A02 = b * e - c * d
    A11 = a * f - c * c
    A12 = b * c - a * e
    A22 = a * d - b * b
    det = a * A00 + b * A01 + c * A02
    tr = a + d + f
    ok = det > _DET_RTOL * tr * tr * tr
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), np.nan)
    g0, g1, g2 = g
    return np.stack([
        (A00 * g0 + A01 * g1 + A02 * g2) * inv,
        (A01 * g0 + A11 * g1 + A12 * g2) * inv,
        (A02 * g0 + A12 * g1 + A22 * g2) * inv,
    ])


def weighted_solve(ne: NormalEquations, w: np.ndarray) -> np.ndarray:
    """Weighted DLT of every point: rows scaled by ``w`` (normal matrix by ``w²``).

    Args:
        ne: the per-camera normal equations.
        w: ``[C, N]`` non-negative weights (ignored where ``ne.usable`` is False).

    Returns:
        ``[3, N]`` points in the scaled frame; NaN where singular.
    """
    w = np.where(ne.usable, w, 0.0)
    # the solution is invariant to a per-point scale of the weights: normalise so that tiny weights
    # (e.g. exp(−e²/σ²) far from the centre) cannot underflow to an all-zero system
    wmax = w.max(axis=0)
    w2 = (w / np.where(wmax > 0, wmax, 1.0)) ** 2
    return solve_sym3(np.einsum("kcn,cn->kn", ne.G, w2), np.einsum("kcn,cn->kn", ne.g, w2))
