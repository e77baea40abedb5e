"""Distillation losses, each term returned separately, and the teacher-label structure.

Terms (one crop; ``vmap`` over a batch):

* ``keypoints``: robust loss on 2D keypoints in crop px. Per keypoint weight
  ``w = group_w · conf · [conf ≥ gate] · [teacher keypoint's pixel inside the infant mask] · [finite]``
  with group weights major12 = head5 = 1.0, other body/hand (0–69) 0.5, face238 0.1.
  ``ρ(r)`` is Geman–McClure ``r² / (r² + σ²)`` (default, σ = ``kpt_scale_px``) or Huber
  (``r²/2δ`` for ``r ≤ δ``, else ``r − δ/2``, divided by δ); loss = ``Σ w ρ / max(Σ w, 1)``.
* ``normals``: mean cosine distance ``1 − n_r·n_t`` over the infant mask eroded by
  ``normal_erode_px`` ∧ rendered mask ∧ not an excluded class (face/neck, hair).
* ``depth``: per frame, closed-form least-squares fit of ``s·D_teacher + o`` to the rendered depth
  over the valid pixels (rendered ∧ mask ∧ finite teacher ∧ not excluded), then mean L1 in mm
  divided by ``depth_scale_mm``. Invariant to any affine change of the teacher depth.
* ``silhouette``: bidirectional over non-excluded pixels: ``extend = Σ M(1 − S) / ΣM`` (grow into
  the mask) + ``retract = Σ (1 − M) S / ΣM`` (leave where the mask excludes).
* ``prior``: ``‖shape‖² + ‖scale coeffs‖²``.

``total = w_kpt·keypoints + w_normal·normals + w_depth·depth + w_silh·silhouette + λ_ss·prior``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from distill.body import BodyRig, forward
from distill.params import ParamLayout
from distill.render import Raster, project, rasterize, soft_silhouette, to_teacher_normals
from mvbench.layouts import joint_set


class TeacherLabels(NamedTuple):
    """Teacher pseudo-labels for one crop (a batch adds a leading axis to every field).

    Attributes:
        keypoints: ``[308,3]`` (x px, y px, conf) in the crop; NaN or conf 0 = missing.
        depth: ``[H,W]`` relative depth (any affine of camera z; NaN = invalid).
        normals: ``[H,W,3]`` unit normals in the teacher's convention.
        segmentation: ``[H,W]`` int32 body-part classes (0 = background).
        mask: ``[H,W]`` bool infant mask.
        det_score: ``[]`` detection score.
    """

    keypoints: jax.Array
    depth: jax.Array
    normals: jax.Array
    segmentation: jax.Array
    mask: jax.Array
    det_score: jax.Array


@dataclasses.dataclass(frozen=True)
class LossConfig:
    """Every weight, sub-weight, gate and class id of the losses (filled from the trainer's TOML)."""

    w_kpt: float = 0.5
    w_normal: float = 0.5
    w_depth: float = 0.5
    w_silh: float = 0.1
    lambda_ss: float = 0.0
    kpt_w_major12: float = 1.0
    kpt_w_head5: float = 1.0
    kpt_w_body: float = 0.5
    kpt_w_face: float = 0.1
    conf_gate: float = 0.3
    kpt_robust: str = "geman_mcclure"
    kpt_scale_px: float = 10.0
    normal_erode_px: int = 2
    depth_scale_mm: float = 10.0
    silh_sigma_px: float = 2.0
    exclude_classes: tuple = (3, 4)  # Sapiens 2: Face_Neck 3, Hair 4 (Sapiens 1: 2, 3)
    normal_transform: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    render_patch: int = 16
    vis_tol_mm: float = 15.0

    def __post_init__(self):
        # lists from a TOML file → tuples, so the config stays hashable (a static jit argument)
        object.__setattr__(self, "exclude_classes", tuple(int(c) for c in self.exclude_classes))
        object.__setattr__(self, "normal_transform", tuple(tuple(float(x) for x in row) for row in self.normal_transform))
        if len(self.normal_transform) != 3 or any(len(row) != 3 for row in self.normal_transform):
            raise ValueError("normal_transform must be 3 × 3")
        if self.kpt_robust not in ("geman_mcclure", "huber"):
            raise ValueError(f"kpt_robust must be 'geman_mcclure' or 'huber', not {self.kpt_robust!r}")


def keypoint_weights(cfg: LossConfig) -> np.ndarray:
    """``[308]`` group weights (major12, head5, other body/hand, face238)."""
    w = np.full(308, cfg.kpt_w_body)
    w[70:] = cfg.kpt_w_face
    w[joint_set("major12")] = cfg.kpt_w_major12
    w[joint_set("head5")] = cfg.kpt_w_head5
    return w


def _robust(r2, cfg: LossConfig):
    s = cfg.kpt_scale_px
    if cfg.kpt_robust == "geman_mcclure":
        return r2 / (r2 + s * s)
    r = jnp.sqrt(r2 + 1e-12)
    return jnp.where(r <= s, 0.5 * r2 / s, r - 0.5 * s) / s


def keypoint_loss(kp_px, labels: TeacherLabels, cfg: LossConfig):
    """``kp_px [308,2]`` predicted crop px vs ``labels.keypoints`` → scalar (see module docstring)."""
    t = labels.keypoints
    H, W = labels.mask.shape
    xy, conf = t[:, :2], t[:, 2]
    finite = jnp.all(jnp.isfinite(t), -1)
    xy = jnp.where(finite[:, None], xy, 0.0)
    conf = jnp.where(finite, conf, 0.0)
    c = jnp.round(xy).astype(jnp.int32)
    inimg = (c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)
    inmask = inimg & labels.mask[jnp.clip(c[:, 1], 0, H - 1), jnp.clip(c[:, 0], 0, W - 1)]
    w = jnp.asarray(keypoint_weights(cfg), kp_px.dtype) * conf * (conf >= cfg.conf_gate) * inmask
    # gated keypoints: no value and an exactly zero gradient, also when kp_px is NaN there
    kp = jnp.where((w > 0)[:, None], kp_px, xy)
    r2 = jnp.sum((kp - xy) ** 2, -1)
    return jnp.sum(w * _robust(r2, cfg)) / jnp.maximum(jnp.sum(w), 1.0)


def _excluded(labels: TeacherLabels, cfg: LossConfig):
    if not cfg.exclude_classes:
        return jnp.zeros(labels.mask.shape, bool)
    return jnp.isin(labels.segmentation, jnp.asarray(cfg.exclude_classes, labels.segmentation.dtype))


def erode(mask, r: int):
    """Binary erosion of ``[H,W]`` bool by a ``(2r+1)²`` square (outside the image counts as False)."""
    if r <= 0:
        return mask
    m = jnp.pad(mask.astype(jnp.float32), r)
    m = jax.lax.reduce_window(m, jnp.inf, jax.lax.min, (2 * r + 1, 2 * r + 1), (1, 1), "VALID")
    return m > 0.5


def normal_loss(raster: Raster, labels: TeacherLabels, cfg: LossConfig):
    """Mean cosine distance over the eroded infant mask ∧ rendered ∧ not excluded."""
    m = erode(labels.mask, cfg.normal_erode_px) & raster.mask & ~_excluded(labels, cfg)
    nt = jnp.where(jnp.isfinite(labels.normals), labels.normals, 0.0)
    nr = to_teacher_normals(raster.normals, cfg.normal_transform)
    cos = jnp.sum(nr * nt, -1)
    return jnp.sum(jnp.where(m, 1.0 - cos, 0.0)) / jnp.maximum(jnp.sum(m), 1.0)


def depth_loss(raster: Raster, labels: TeacherLabels, cfg: LossConfig):
    """Affine-aligned L1 depth (mm / ``depth_scale_mm``); 0 when fewer than 2 valid pixels."""
    m = raster.mask & labels.mask & jnp.isfinite(labels.depth) & ~_excluded(labels, cfg)
    wt = m.astype(raster.depth.dtype)
    n = jnp.maximum(jnp.sum(wt), 1.0)
    dt = jnp.where(m, labels.depth, 0.0)
    dr = raster.depth
    mt, mr = jnp.sum(wt * dt) / n, jnp.sum(wt * dr) / n
    var = jnp.sum(wt * (dt - mt) ** 2) / n
    cov = jnp.sum(wt * (dt - mt) * (dr - mr)) / n
    s = cov / jnp.where(var > 1e-12, var, 1.0) * (var > 1e-12)
    o = mr - s * mt
    return jnp.sum(wt * jnp.abs(s * dt + o - dr)) / n / cfg.depth_scale_mm


def silhouette_loss(silh, labels: TeacherLabels, cfg: LossConfig):
    """(extend, retract) of the soft silhouette ``[H,W]`` against the infant mask."""
    keep = ~_excluded(labels, cfg)
    M = (labels.mask & keep).astype(silh.dtype)
    out = ((~labels.mask) & keep).astype(silh.dtype)
    area = jnp.maximum(jnp.sum(M), 1.0)
    return jnp.sum(M * (1 - silh)) / area, jnp.sum(out * silh) / area


def prior_loss(params, layout: ParamLayout):
    """``‖shape‖² + ‖scale coefficients‖²``."""
    return jnp.sum(params[layout.slice("shape")] ** 2) + jnp.sum(params[layout.slice("scale")] ** 2)


def loss_weights(cfg: LossConfig) -> dict[str, float]:
    """Weight of each term in ``total``."""
    return {"keypoints": cfg.w_kpt, "normals": cfg.w_normal, "depth": cfg.w_depth, "silhouette": cfg.w_silh,
            "prior": cfg.lambda_ss}


def compute_losses(rig: BodyRig, params, K, labels: TeacherLabels, cfg: LossConfig) -> dict:
    """Body → render → every term for one crop.

    Args:
        rig: the body; params: ``[P]``; K: ``[3,3]`` crop intrinsics; labels: one crop's teacher labels
            (their ``[H,W]`` shape sets the render size); cfg: the configuration.

    Returns:
        dict of scalars: keypoints, normals, depth, silhouette, silhouette_extend,
        silhouette_retract, prior, total.
    """
    size = labels.mask.shape
    out = forward(rig, params)
    raster = rasterize(out.vertices, rig.faces, K, size, patch=cfg.render_patch)
    silh = soft_silhouette(out.vertices, rig.faces, K, size, cfg.silh_sigma_px, raster=raster,
                           vis_tol_mm=cfg.vis_tol_mm)
    kp_px, _ = project(out.keypoints, K)
    ext, ret = silhouette_loss(silh, labels, cfg)
    terms = {"keypoints": keypoint_loss(kp_px, labels, cfg), "normals": normal_loss(raster, labels, cfg),
             "depth": depth_loss(raster, labels, cfg), "silhouette": ext + ret, "prior": prior_loss(params, rig.layout)}
    total = sum(w * terms[k] for k, w in loss_weights(cfg).items())
    return terms | {"silhouette_extend": ext, "silhouette_retract": ret, "total": total}
