"""Frame acceptance for distillation: pure functions, thresholds as arguments (numpy or jnp).

Before the teacher: detection score > ``min_score``, mask area ≥ ``min_mask_px`` and the mask not
touching the frame edge. After the teacher: IoU(mask, teacher body segmentation) > ``min_iou`` or
at least ``min_inside`` of the mask inside the teacher's body segmentation.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
from jaxtyping import Array, Bool, Float, Int

Mask = Bool[np.ndarray | Array, "H W"]


def touches_edge(mask: Mask, margin_px: int = 1, xp: ModuleType = np) -> Bool[np.ndarray | Array, ""]:
    """Whether any mask pixel lies within ``margin_px`` of the frame border (``mask [H,W]`` bool)."""
    m = max(int(margin_px), 1)
    return xp.any(mask[:m]) | xp.any(mask[-m:]) | xp.any(mask[:, :m]) | xp.any(mask[:, -m:])


def accept_detection(
    det_score: float | Float[np.ndarray | Array, ""],
    mask: Mask,
    *,
    min_score: float = 0.5,
    min_mask_px: int = 5000,
    edge_margin_px: int = 1,
    xp: ModuleType = np,
) -> Bool[np.ndarray | Array, ""]:
    """Pre-teacher gate on a full-frame detection (``mask [H,W]`` bool; NaN score rejects)."""
    return (det_score > min_score) & (xp.sum(mask) >= min_mask_px) & ~touches_edge(mask, edge_margin_px, xp)


def mask_iou(a: Mask, b: Mask, xp: ModuleType = np) -> Float[np.ndarray | Array, ""]:
    """Intersection over union of two bool masks (0 when both are empty)."""
    inter = xp.sum(a & b)
    union = xp.sum(a | b)
    return xp.where(union > 0, inter / xp.maximum(union, 1), 0.0)


def fraction_inside(a: Mask, b: Mask, xp: ModuleType = np) -> Float[np.ndarray | Array, ""]:
    """``|a ∧ b| / |a|`` (0 for an empty ``a``)."""
    n = xp.sum(a)
    return xp.where(n > 0, xp.sum(a & b) / xp.maximum(n, 1), 0.0)


def accept_teacher(
    mask: Mask,
    segmentation: Int[np.ndarray | Array, "H W"],
    *,
    min_iou: float = 0.35,
    min_inside: float = 0.7,
    background_class: int = 0,
    xp: ModuleType = np,
) -> Bool[np.ndarray | Array, ""]:
    """Post-teacher gate: the infant mask agrees with the teacher's body segmentation
    (``segmentation [H,W]`` int, body = any class other than ``background_class``)."""
    body = segmentation != background_class
    return (mask_iou(mask, body, xp) > min_iou) | (fraction_inside(mask, body, xp) >= min_inside)
