"""Distillation losses, each term returned separately, and the teacher-label structure.

Terms (one crop; ``vmap`` over a batch). ``M`` is the teacher's infant mask less the excluded
classes (face/neck, hair), ``R`` the rendered foreground:

* keypoints, one term per group, each ``L_g = Σ_g c ρ(r) / Σ_g c`` over the group's **gated**
  keypoints (``c`` = confidence, gated to 0 below ``conf_gate``, outside the infant mask at the
  teacher keypoint's own pixel, or missing); 0 when a group has none. Groups (Goliath-308):
  ``kpt_major`` (12 major joints), ``kpt_head`` (5 head anchors), ``kpt_body`` (all 70 body and
  hand keypoints) and ``kpt_face`` (238 dense face landmarks). Weights in the objective:
  ``kpt_w_major12`` = ``kpt_w_head5`` = 1.0, ``w_kpt`` = 0.5 on the body group, ``kpt_w_face`` =
  0.1 — the paper's loss-composition table (Table 3) weights exactly.
  ``r`` is the residual in **full-image pixels** (crop px ÷ the crop's px per image px), so the
  kernel's scale does not depend on the crop size. ``ρ`` is the scaled Huber loss (default)
  ``ρ(r) = r²/(2δ²)`` for ``r ≤ δ``, else ``(r − δ/2)/δ`` — about ``r/δ`` for large residuals — with
  ``δ = kpt_scale_px`` = 4 image px: a residual distribution with the paper's converged PCK@10 of
  0.42 (Rayleigh, mean residual ≈ 12 px) gives ``L ≈ 2.5``, the paper's 2.37 / 2.40 for the major
  joints and head; or Geman–McClure ``r²/(r² + δ²)`` (bounded by 1, redescending).
* ``normals``: over the eroded mask ``M_e`` (``normal_erode_px``): ``[Σ_{M_e∧R} (1 − n_r·n_t) +
  2 · |M_e ∧ ¬R|] / |M_e|`` — normalised by the teacher's mask area, and a mask pixel the render does
  not cover costs 2, the largest cosine distance, so moving the body off the mask never lowers it.
* ``depth``: per frame, closed-form least-squares fit of ``s·D_teacher + o`` to the rendered depth
  over ``M ∧ R`` (finite teacher depth), then ``[Σ_{M∧R} min(|e| / depth_scale_mm, depth_cap) +
  depth_cap · |M ∧ ¬R|] / |M|``: a truncated L1 (in units of ``depth_scale_mm``) whose cap is also
  the cost of an uncovered mask pixel, so leaving the mask is never cheaper. Invariant to any affine
  change of the teacher depth.
* ``silhouette``: bidirectional over non-excluded pixels: ``extend = Σ M(1 − S) / |M|`` (grow into
  the mask) + ``retract = Σ (1 − M) S / |M|`` (leave where the mask excludes), ``S`` the soft
  silhouette (back-face and depth culling detached).
* ``prior``: ``‖shape‖² + ‖scale coeffs‖²``.

``total = Σ_g w_g·kpt_g + w_normal·normals + w_depth·depth + w_silh·silhouette + λ_ss·prior``
(:func:`loss_weights` names every weight; the trainer logs every term with its weight).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from distill.body import BodyRig, forward
from distill.config_sections import LossConfig
from distill.params import ParamLayout
from distill.render import (
    Lens,
    Raster,
    SilhouetteParams,
    project,
    rasterize,
    soft_silhouette,
    to_teacher_normals,
)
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


#: keypoint groups, in log order: (term name, Goliath-308 indices, LossConfig weight field)
KPT_GROUPS = (
    ("kpt_major", "major12", "kpt_w_major12"),
    ("kpt_head", "head5", "kpt_w_head5"),
    ("kpt_body", "body70", "w_kpt"),
    ("kpt_face", "face238", "kpt_w_face"),
)


def keypoint_groups() -> dict[str, np.ndarray]:
    """``{term: [308] bool}`` membership of each keypoint group (body = keypoints 0–69)."""
    out = {}
    for term, name, _ in KPT_GROUPS:
        m = np.zeros(308, bool)
        m[np.arange(70) if name == "body70" else joint_set(name)] = True
        out[term] = m
    return out


def _robust(r2, cfg: LossConfig):
    s = cfg.kpt_scale_px
    if cfg.kpt_robust == "geman_mcclure":
        return r2 / (r2 + s * s)
    r = jnp.sqrt(r2 + 1e-12)
    return jnp.where(r <= s, 0.5 * r2 / s, r - 0.5 * s) / s


def keypoint_losses(
    kp_px: Float[Array, "308 2"],
    labels: TeacherLabels,
    cfg: LossConfig,
    px_per_image_px: float | Float[Array, ""] = 1.0,
) -> dict[str, Float[Array, ""]]:
    """``kp_px [308,2]`` predicted crop px vs ``labels.keypoints`` → ``{group term: scalar}``.

    ``px_per_image_px``: crop px per full-image px (residuals are scored in image px).
    """
    t = labels.keypoints
    H, W = labels.mask.shape
    xy, conf = t[:, :2], t[:, 2]
    finite = jnp.all(jnp.isfinite(t), -1)
    xy = jnp.where(finite[:, None], xy, 0.0)
    conf = jnp.where(finite, conf, 0.0)
    c = jnp.round(xy).astype(jnp.int32)
    inimg = (c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)
    inmask = inimg & labels.mask[jnp.clip(c[:, 1], 0, H - 1), jnp.clip(c[:, 0], 0, W - 1)]
    w = conf * (conf >= cfg.conf_gate) * inmask
    # gated keypoints: no value and an exactly zero gradient, also when kp_px is NaN there
    kp = jnp.where((w > 0)[:, None], kp_px, xy)
    r2 = jnp.sum((kp - xy) ** 2, -1) / jnp.asarray(px_per_image_px, kp_px.dtype) ** 2
    rho = _robust(r2, cfg)
    out = {}
    for term, m in keypoint_groups().items():
        wg = jnp.where(jnp.asarray(m), w, 0.0)
        n = jnp.sum(wg)
        out[term] = jnp.where(n > 0, jnp.sum(wg * rho) / jnp.where(n > 0, n, 1.0), 0.0)
    return out


def _excluded(labels: TeacherLabels, cfg: LossConfig):
    if not cfg.exclude_classes:
        return jnp.zeros(labels.mask.shape, bool)
    return jnp.isin(labels.segmentation, jnp.asarray(cfg.exclude_classes, labels.segmentation.dtype))


def erode(mask: Bool[Array, "H W"], r: int) -> Bool[Array, "H W"]:
    """Binary erosion of ``[H,W]`` bool by a ``(2r+1)²`` square (outside the image counts as False)."""
    if r <= 0:
        return mask
    m = jnp.pad(mask.astype(jnp.float32), r)
    m = jax.lax.reduce_window(m, jnp.inf, jax.lax.min, (2 * r + 1, 2 * r + 1), (1, 1), "VALID")
    return m > 0.5


def normal_loss(raster: Raster, labels: TeacherLabels, cfg: LossConfig) -> Float[Array, ""]:
    """Cosine distance over the eroded mask, normalised by its area; uncovered mask pixels cost 2."""
    m = erode(labels.mask, cfg.normal_erode_px) & ~_excluded(labels, cfg)
    nt = jnp.where(jnp.isfinite(labels.normals), labels.normals, 0.0)
    nr = to_teacher_normals(raster.normals, cfg.normal_transform)
    cost = jnp.where(raster.mask, 1.0 - jnp.sum(nr * nt, -1), 2.0)
    return jnp.sum(jnp.where(m, cost, 0.0)) / jnp.maximum(jnp.sum(m), 1.0)


def depth_loss(raster: Raster, labels: TeacherLabels, cfg: LossConfig) -> Float[Array, ""]:
    """Affine-aligned, truncated L1 depth over the mask, normalised by its area (uncovered mask pixels
    cost ``depth_cap``); 0 for an empty mask."""
    mask = labels.mask & ~_excluded(labels, cfg)
    m = raster.mask & mask & jnp.isfinite(labels.depth)
    wt = m.astype(raster.depth.dtype)
    n = jnp.maximum(jnp.sum(wt), 1.0)
    dt = jnp.where(m, labels.depth, 0.0)
    dr = raster.depth
    mt, mr = jnp.sum(wt * dt) / n, jnp.sum(wt * dr) / n
    var = jnp.sum(wt * (dt - mt) ** 2) / n
    cov = jnp.sum(wt * (dt - mt) * (dr - mr)) / n
    s = cov / jnp.where(var > 1e-12, var, 1.0) * (var > 1e-12)
    o = mr - s * mt
    e = jnp.minimum(jnp.abs(s * dt + o - dr) / cfg.depth_scale_mm, cfg.depth_cap)
    uncovered = mask & ~raster.mask
    return (jnp.sum(wt * e) + cfg.depth_cap * jnp.sum(uncovered)) / jnp.maximum(jnp.sum(mask), 1.0)


def silhouette_loss(
    silh: Float[Array, "H W"], labels: TeacherLabels, cfg: LossConfig
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """(extend, retract) of the soft silhouette ``[H,W]`` against the infant mask."""
    keep = ~_excluded(labels, cfg)
    M = (labels.mask & keep).astype(silh.dtype)
    out = ((~labels.mask) & keep).astype(silh.dtype)
    area = jnp.maximum(jnp.sum(M), 1.0)
    return jnp.sum(M * (1 - silh)) / area, jnp.sum(out * silh) / area


def prior_loss(params: Float[Array, " P"], layout: ParamLayout) -> Float[Array, ""]:
    """``‖shape‖² + ‖scale coefficients‖²``."""
    return jnp.sum(params[layout.slice("shape")] ** 2) + jnp.sum(params[layout.slice("scale")] ** 2)


def loss_weights(cfg: LossConfig) -> dict[str, float]:
    """Weight of each term in ``total`` (log order: keypoint groups, dense terms, prior)."""
    kpt = {term: float(getattr(cfg, field)) for term, _, field in KPT_GROUPS}
    return kpt | {
        "normals": cfg.w_normal,
        "depth": cfg.w_depth,
        "silhouette": cfg.w_silh,
        "prior": cfg.lambda_ss,
    }


def compute_losses(
    rig: BodyRig,
    params: Float[Array, " P"],
    K: Float[Array, "3 3"],
    labels: TeacherLabels,
    cfg: LossConfig,
    lens: Lens | None = None,
) -> dict[str, Float[Array, ""]]:
    """Body → render → every term for one crop.

    Args:
        rig: the body; params: ``[P]``; K: ``[3,3]`` crop intrinsics; labels: one crop's teacher labels
            (their ``[H,W]`` shape sets the render size); cfg: the configuration; lens: ``(K_full [3,3],
            dist [8])`` of the full camera — used for the projection when ``cfg.lens`` (else pinhole
            ``K``), and for the crop's px per image px (else 1).

    Returns:
        dict of scalars: kpt_major, kpt_head, kpt_body, kpt_face, normals, depth, silhouette,
        silhouette_extend, silhouette_retract, prior, total.
    """
    size = labels.mask.shape
    proj = lens if (cfg.lens and lens is not None) else None
    out = forward(rig, params)
    raster = rasterize(out.vertices, rig.faces, K, size, patch=cfg.render_patch, lens=proj)
    silh = soft_silhouette(
        out.vertices,
        rig.faces,
        K,
        size,
        SilhouetteParams(sigma_px=cfg.silh_sigma_px, vis_tol_mm=cfg.vis_tol_mm),
        raster=raster,
        lens=proj,
    )
    kp_px, _ = project(out.keypoints, K, lens=proj)
    scale = 1.0 if lens is None else K[0, 0] / lens[0][0, 0]
    ext, ret = silhouette_loss(silh, labels, cfg)
    terms = keypoint_losses(kp_px, labels, cfg, scale) | {
        "normals": normal_loss(raster, labels, cfg),
        "depth": depth_loss(raster, labels, cfg),
        "silhouette": ext + ret,
        "prior": prior_loss(params, rig.layout),
    }
    total = sum(w * terms[k] for k, w in loss_weights(cfg).items())
    return terms | {"silhouette_extend": ext, "silhouette_retract": ret, "total": total}
