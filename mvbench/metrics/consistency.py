"""Multi-view consistency readouts of a model: triangulate its own 2D keypoints, reproject, score.

This composes :func:`mvbench.triangulation.triangulate` with the reprojection metrics
(non-facial keypoints, confidence > 0.5, GC at 5 and 10 px).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from jaxtyping import Float, Int

from mvbench.metrics.reprojection import gc, mean_reprojection, reprojection_errors

if TYPE_CHECKING:
    from mvbench.camera import Rig


def consistency(
    rig: Rig,
    keypoints: Float[np.ndarray, "cams frames joints 3"],
    joints: Int[np.ndarray, " k"] | None = None,
    gate: float = 0.5,
    d_px: Sequence[float] = (5.0, 10.0),
    **triangulate_kw: Any,
) -> dict[str, tuple[float, int]]:
    """Reprojection error and GC_d of a model's own keypoints across a rig.

    Args:
        rig: :class:`mvbench.Rig`.
        keypoints: ``[C, T, J, 3]`` x px, y px, confidence.
        joints: optional indices along J to score (e.g. non-facial 0–69); all are triangulated.
        gate: strict confidence gate of the scored detections.
        d_px: GC thresholds, px.
        **triangulate_kw: passed to :func:`mvbench.triangulation.triangulate`.

    Returns:
        ``{"reproj_px": (mean, n), "gc5": (fraction, n), ...}`` keyed ``gc{d:g}``.
    """
    from mvbench.triangulation import triangulate

    kp = np.asarray(keypoints, dtype=np.float64)
    tri = triangulate(rig, kp, **triangulate_kw)
    err = reprojection_errors(rig, tri.points, kp)
    conf = kp[..., 2]
    detected = np.isfinite(kp[..., :2]).all(-1)
    if joints is not None:
        idx = np.asarray(joints)
        err, conf, detected = err[..., idx], conf[..., idx], detected[..., idx]
    conf = np.where(detected, conf, np.nan)
    out = {"reproj_px": mean_reprojection(err, conf, gate)}
    for d in d_px:
        out[f"gc{d:g}"] = gc(err, conf, d, gate)
    return out
