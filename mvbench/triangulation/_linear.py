"""The centred, scaled frame every DLT is solved in (float64; numpy, computed once per rig).

Each usable detection (x, y) in undistorted normalised coordinates contributes the two rows
``x·P₃ − P₁`` and ``y·P₃ − P₂`` of ``P = [R | t]`` acting on ``[X; 1]``, each row multiplied by the
detection's weight ``w`` (so the normal matrix carries ``w²``). The homogeneous DLT (default: the
smallest singular vector of those rows in world mm) depends on the world's parameterisation, the
inhomogeneous one (least squares in ``X``) does not; both are solved in a frame centred on the
cameras and scaled by their spread, the homogeneous one through the equivalent generalised
eigenproblem (:func:`mvbench.triangulation._kernels._solve.homogeneous`), so a per-point
``np.linalg.svd`` of the world-mm rows gives the same answer.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float


def scaled_frame(
    R: Float[np.ndarray, "cams 3 3"],
    t: Float[np.ndarray, "cams 3"],
) -> tuple[Float[np.ndarray, "3"], float, Float[np.ndarray, "cams 3"]]:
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
