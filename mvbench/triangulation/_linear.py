"""The centred, scaled frame every DLT is solved in (float64; numpy, computed once per rig).

The DLT used throughout is the *inhomogeneous* linear least-squares form: each usable detection
(x, y) in undistorted normalised coordinates contributes the two rows ``x·P₃ − P₁`` and
``y·P₃ − P₂`` of ``P = [R | t]`` acting on ``[X; 1]``, each row multiplied by the detection's weight
``w`` (so the normal matrix carries ``w²``), and the 3D point minimises the weighted sum of squared
rows. Unlike the homogeneous SVD form this does not depend on how the world is parameterised, so
it is solved in a frame centred on the cameras and scaled by their spread, where a noise-free
configuration is recovered to ~1e-9 mm and a per-point ``np.linalg.lstsq`` reference gives the same
answer. The per-point solves themselves are compiled (:mod:`mvbench.triangulation._kernels`).
"""

from __future__ import annotations

import numpy as np


def scaled_frame(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre/scale of a well-conditioned frame and each camera's ``[R | t']`` in it.

    World ``X = center + scale·X'``; the camera map becomes ``R X' + (R center + t)/scale`` up to the
    uniform factor ``scale`` (which does not change the least-squares solution or the projection).

    Args:
        R: ``[C, 3, 3]`` world → camera rotations.
        t: ``[C, 3]`` translations, mm.

    Returns:
        ``(center [3] mm, scale mm, t_scaled [C, 3])``.
    """
    centers = -np.einsum("cji,cj->ci", R, t)
    center = centers.mean(axis=0) if len(R) else np.zeros(3)
    scale = float(np.sqrt(np.mean(np.sum((centers - center) ** 2, axis=-1)))) if len(R) else 1.0
    scale = scale if scale > 1e-9 else 1.0
    t_scaled = (np.einsum("cij,j->ci", R, center) + t) / scale
    return center, scale, t_scaled
