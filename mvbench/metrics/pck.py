"""Same-view 2D agreement: PCK@r against a reference model's keypoints (DESIGN §6)."""

from __future__ import annotations

import numpy as np


def pck(pred_xy, ref, radius_px: float, conf_gate: float = 0.3, joints=None) -> tuple[float, int]:
    """Fraction of reference keypoints that the prediction hits within ``radius_px``.

    Args:
        pred_xy: ``[..., J, ≥2]`` predicted pixels (extra channels, e.g. confidence, ignored).
        ref: ``[..., J, 3]`` reference x px, y px, confidence (same camera and frames).
        radius_px: hit radius, px (a hit is distance ≤ radius).
        conf_gate: a reference keypoint counts when its confidence ≥ gate and its coordinates are
            finite.
        joints: optional index array / group selecting keypoints along J (e.g. body 0–69).

    Returns:
        ``(fraction, n)`` with n the number of counted reference keypoints; a NaN prediction is a
        miss; ``(nan, 0)`` when nothing counts.
    """
    pred = np.asarray(pred_xy, dtype=np.float64)[..., :2]
    ref = np.asarray(ref, dtype=np.float64)
    if pred.shape[:-1] != ref.shape[:-1]:
        raise ValueError(f"pred {pred.shape} and ref {ref.shape} differ in leading shape")
    if joints is not None:
        idx = np.asarray(joints)
        pred, ref = pred[..., idx, :], ref[..., idx, :]
    with np.errstate(invalid="ignore"):
        counted = np.isfinite(ref[..., :2]).all(axis=-1) & (ref[..., 2] >= conf_gate)
        dist = np.sqrt(np.sum((pred - ref[..., :2]) ** 2, axis=-1))
        hit = counted & (dist <= radius_px)
    n = int(counted.sum())
    return (float(hit.sum() / n) if n else float("nan")), n
