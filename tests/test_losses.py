"""Losses (affine depth invariance, per-group keypoint terms and their gating, the kernel's scale,
mask-area normalisation of the dense terms, exclusions, totals) and frame gating."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from distill import gating
from distill.body import uv_sphere
from distill.losses import (
    LossConfig,
    TeacherLabels,
    compute_losses,
    depth_loss,
    erode,
    keypoint_groups,
    keypoint_losses,
    loss_weights,
    normal_loss,
    silhouette_loss,
)
from distill.params import rest_params
from distill.render import rasterize
from distill.rig_infant import infant_rig

H, W = 48, 64
K = jnp.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])


def labels(**kw):
    base = dict(
        keypoints=jnp.zeros((308, 3)),
        depth=jnp.zeros((H, W)),
        normals=jnp.zeros((H, W, 3)),
        segmentation=jnp.zeros((H, W), jnp.int32),
        mask=jnp.zeros((H, W), bool),
        det_score=jnp.asarray(1.0),
    )
    return TeacherLabels(**(base | kw))


@pytest.fixture(scope="module")
def sphere_raster():
    v, f = uv_sphere(16, 32)
    return rasterize(jnp.asarray(v * 200.0 + [0, 0, 1000.0], jnp.float32), jnp.asarray(f), K, (H, W))


def test_depth_loss_invariant_to_teacher_scale_and_offset(sphere_raster):
    r = sphere_raster
    rng = np.random.default_rng(0)
    teacher = jnp.asarray(np.asarray(r.depth) + rng.normal(size=(H, W)) * 3.0, jnp.float32)
    cfg = LossConfig()
    base = float(depth_loss(r, labels(depth=teacher, mask=r.mask), cfg))
    assert 0.015 < base < 0.035  # mean |N(0, 3 mm)| ≈ 2.4 mm, in units of depth_scale_mm = 100
    for a, b in ((0.001, 5.0), (-3.0, 100.0), (250.0, -7.0)):
        assert float(depth_loss(r, labels(depth=a * teacher + b, mask=r.mask), cfg)) == pytest.approx(
            base, rel=2e-3
        )
    # an exact affine copy of the rendered depth costs nothing
    assert float(depth_loss(r, labels(depth=0.01 * r.depth + 3.0, mask=r.mask), cfg)) < 1e-3


def test_excluded_classes_are_removed_from_depth_and_normals(sphere_raster):
    r = sphere_raster
    seg = jnp.where(jnp.arange(W)[None, :] < 32, 3, 1).astype(jnp.int32) * jnp.ones((H, 1), jnp.int32)
    bad = jnp.where(seg == 3, 1e4, r.depth)  # garbage only on Face_Neck
    cfg = LossConfig()
    assert float(depth_loss(r, labels(depth=bad, mask=r.mask, segmentation=seg), cfg)) < 1e-3
    # not excluded, the garbage half (after the affine fit) costs up to the cap (1) per pixel
    assert (
        float(
            depth_loss(
                r,
                labels(depth=bad, mask=r.mask, segmentation=seg),
                LossConfig(face_neck_classes=(), hair_classes=()),
            )
        )
        > 0.2
    )
    nt = jnp.where((seg == 3)[..., None], -r.normals, r.normals)
    assert float(normal_loss(r, labels(normals=nt, mask=r.mask, segmentation=seg), cfg)) < 1e-5
    assert (
        float(
            normal_loss(
                r,
                labels(normals=nt, mask=r.mask, segmentation=seg),
                LossConfig(face_neck_classes=(), hair_classes=()),
            )
        )
        > 0.5
    )
    # silhouette disabled there: an empty mask over the excluded half costs nothing there
    s = r.mask.astype(jnp.float32)
    ext, ret = silhouette_loss(s, labels(mask=r.mask & (seg != 3), segmentation=seg), cfg)
    assert float(ret) == 0.0 and float(ext) == 0.0


def _kpt_sum(pred, lab, cfg, scale=1.0):
    return sum(keypoint_losses(pred, lab, cfg, scale).values())


def test_gated_keypoints_contribute_nothing():
    rng = np.random.default_rng(0)
    t = np.zeros((308, 3))
    t[:, 0], t[:, 1] = rng.uniform(5, 58, 308), rng.uniform(5, 42, 308)
    t[:, 2] = rng.uniform(0.5, 1.0, 308)
    mask = np.zeros((H, W), bool)
    mask[:, :40] = True
    low = np.arange(308) % 5 == 0
    t[low, 2] = 0.2  # below the 0.3 gate
    outside = t[:, 0] >= 39.5  # outside the infant mask at their own pixel
    t[7] = np.nan  # missing
    gated = low | outside
    gated[7] = True
    lab = labels(keypoints=jnp.asarray(t, jnp.float32), mask=jnp.asarray(mask))
    pred = jnp.asarray(t[:, :2] + rng.normal(size=(308, 2)) * 3, jnp.float32)
    pred = jnp.where(jnp.isfinite(pred), pred, 0.0)
    cfg = LossConfig()
    base, g = jax.value_and_grad(_kpt_sum)(pred, lab, cfg)
    moved = pred.at[np.nonzero(gated)[0]].add(50.0).at[7].set(jnp.nan)
    assert float(_kpt_sum(moved, lab, cfg)) == pytest.approx(float(base), rel=1e-6)
    assert float(jnp.abs(g[gated]).max()) == 0.0 and float(jnp.abs(g[~gated]).max()) > 0
    g_nan = jax.grad(_kpt_sum)(moved, lab, cfg)
    assert bool(jnp.all(jnp.isfinite(g_nan))) and float(jnp.abs(g_nan[gated]).max()) == 0.0


def test_each_group_is_normalised_over_its_own_gated_keypoints():
    """Every group's term is its own confidence-weighted mean of the Huber kernel (residuals in
    image px), whatever the other groups hold; a group with no gated keypoint is 0."""
    rng = np.random.default_rng(1)
    t = np.zeros((308, 3))
    t[:, 0], t[:, 1] = rng.uniform(5, 58, 308), rng.uniform(5, 42, 308)
    t[:, 2] = rng.uniform(0.3, 1.0, 308)
    t[rng.random(308) < 0.2, 2] = 0.1  # gated by confidence
    lab = labels(keypoints=jnp.asarray(t, jnp.float32), mask=jnp.ones((H, W), bool))
    pred = np.asarray(t[:, :2] + rng.normal(size=(308, 2)) * 2.0)
    cfg = LossConfig()
    scale = 0.25  # crop px per image px: residuals are 4× larger in image px
    out = keypoint_losses(jnp.asarray(pred, jnp.float32), lab, cfg, scale)
    groups = keypoint_groups()
    assert [int(groups[k].sum()) for k in ("kpt_major", "kpt_head", "kpt_body", "kpt_face")] == [
        12,
        5,
        70,
        238,
    ]
    r = np.linalg.norm(pred - t[:, :2], axis=-1) / scale
    d = cfg.kpt_scale_px
    rho = np.where(r <= d, 0.5 * r**2 / d, r - 0.5 * d) / d
    c = t[:, 2] * (t[:, 2] >= 0.3)
    for term, m in groups.items():
        ref = np.sum(c[m] * rho[m]) / np.sum(c[m])
        assert float(out[term]) == pytest.approx(ref, rel=1e-5), term
    # the face's 238 landmarks do not dilute the major joints: a 10× worse face moves only its term
    worse = pred.copy()
    worse[groups["kpt_face"]] = (
        t[groups["kpt_face"], :2] + (pred[groups["kpt_face"]] - t[groups["kpt_face"], :2]) * 10
    )
    out2 = keypoint_losses(jnp.asarray(worse, jnp.float32), lab, cfg, scale)
    assert float(out2["kpt_face"]) > 5 * float(out["kpt_face"])
    for term in ("kpt_major", "kpt_head", "kpt_body"):
        assert float(out2[term]) == pytest.approx(float(out[term]), rel=1e-6)
    # no gated head anchor: the head term is 0 (not NaN), the others unchanged
    t2 = t.copy()
    t2[groups["kpt_head"], 2] = 0.0
    out3 = keypoint_losses(
        jnp.asarray(pred, jnp.float32), lab._replace(keypoints=jnp.asarray(t2, jnp.float32)), cfg, scale
    )
    assert float(out3["kpt_head"]) == 0.0 and float(out3["kpt_major"]) == pytest.approx(
        float(out["kpt_major"]), rel=1e-6
    )
    w = loss_weights(cfg)
    assert [w[k] for k in ("kpt_major", "kpt_head", "kpt_body", "kpt_face")] == [
        1.0,
        1.0,
        0.5,
        pytest.approx(0.1),
    ]


def test_kernel_scale_gives_the_papers_magnitudes():
    """Residuals at the paper's converged agreement (PCK@10 px = 0.42: isotropic Gaussian 2D error,
    σ = 9.6 image px) give a keypoint term near the paper's 2.37–2.40 (major joints, head)."""
    rng = np.random.default_rng(2)
    sigma = np.sqrt(50.0 / -np.log(1 - 0.42))
    t = np.zeros((308, 3))
    t[:, :2] = rng.uniform(10, 30, (308, 2))
    t[:, 2] = 1.0
    lab = labels(keypoints=jnp.asarray(t, jnp.float32), mask=jnp.ones((H, W), bool))
    vals = []
    for _ in range(40):
        err = rng.normal(size=(308, 2)) * sigma
        assert 0.3 < np.mean(np.linalg.norm(err, axis=-1) < 10) < 0.55
        vals.append(
            float(
                keypoint_losses(jnp.asarray(t[:, :2] + err * 0.1, jnp.float32), lab, LossConfig(), 0.1)[
                    "kpt_body"
                ]
            )
        )
    assert 2.2 < np.mean(vals) < 2.8


def test_erode_and_gating_thresholds():
    m = jnp.zeros((20, 20), bool).at[5:15, 5:15].set(True)
    assert int(erode(m, 2).sum()) == 36 and int(erode(jnp.ones((6, 6), bool), 1).sum()) == 16
    full = np.zeros((200, 200), bool)
    full[40:140, 40:140] = True  # 10,000 px
    assert gating.accept_detection(0.9, full)
    assert not gating.accept_detection(0.5, full)
    assert not gating.accept_detection(0.9, full, min_mask_px=10001)
    edge = full.copy()
    edge[0, 50] = True
    assert not gating.accept_detection(0.9, edge)
    seg = np.zeros((200, 200), int)
    seg[40:140, 40:90] = 5  # half the mask: IoU 0.5
    assert gating.accept_teacher(full, seg) and not gating.accept_teacher(full, seg, min_iou=0.5)
    seg2 = np.zeros((200, 200), int)
    seg2[0:200, 30:200] = 2  # mask fully inside, IoU 10000/34000 < 0.35
    assert gating.mask_iou(full, seg2 > 0) < 0.35 and gating.accept_teacher(full, seg2)
    assert not gating.accept_teacher(full, np.zeros((200, 200), int))
    assert bool(gating.accept_teacher(jnp.asarray(full), jnp.asarray(seg), xp=jnp))


def test_compute_losses_terms_and_total():
    rig = infant_rig(spacing_mm=14.0)
    p = jnp.asarray(rest_params(rig, 1200.0), jnp.float32).at[rig.layout.slice("shape")].set(1.0)
    Kc = jnp.array([[150.0, 0, 31.5], [0, 150.0, 23.5], [0, 0, 1]])
    cfg = LossConfig(lambda_ss=0.3)
    from distill.body import forward

    out = forward(rig, p)
    r = rasterize(out.vertices, rig.faces, Kc, (H, W), patch=16)
    lab = labels(depth=r.depth * 2 + 1, normals=r.normals, mask=r.mask, segmentation=r.mask.astype(jnp.int32))
    f = jax.jit(compute_losses, static_argnums=(4,))
    terms = f(rig, p, Kc, lab, cfg)
    assert float(terms["depth"]) < 1e-3 and float(terms["normals"]) < 1e-3
    assert float(terms["prior"]) == pytest.approx(10.0)
    weights = loss_weights(cfg)
    assert {k: weights[k] for k in ("normals", "depth", "silhouette", "prior")} == {
        "normals": 0.5,
        "depth": 0.5,
        "silhouette": 0.1,
        "prior": 0.3,
    }
    tot = sum(w * float(terms[k]) for k, w in weights.items())
    assert float(terms["total"]) == pytest.approx(tot, rel=1e-5)
    assert float(terms["silhouette"]) == pytest.approx(
        float(terms["silhouette_extend"] + terms["silhouette_retract"])
    )


def test_leaving_the_mask_raises_the_dense_terms(sphere_raster):
    """Teacher labels from a sphere; the same sphere rendered shifted sideways, step by step, until
    it leaves the crop: depth and normals rise at every step to the uncovered costs (depth cap 1,
    normals 2); the silhouette stays above its on-mask value (its soft edge) and ends at extend = 1."""
    from distill.render import SilhouetteParams, soft_silhouette

    r0 = sphere_raster
    lab = labels(
        depth=0.5 * r0.depth + 7.0, normals=r0.normals, mask=r0.mask, segmentation=r0.mask.astype(jnp.int32)
    )
    cfg = LossConfig()
    v, f = uv_sphere(16, 32)
    out = []
    for dx in (0.0, 60.0, 150.0, 300.0, 1200.0):
        verts = jnp.asarray(v * 200.0 + [dx, 0, 1000.0], jnp.float32)
        r = rasterize(verts, jnp.asarray(f), K, (H, W))
        s = soft_silhouette(
            verts, jnp.asarray(f), K, (H, W), SilhouetteParams(sigma_px=cfg.silh_sigma_px), raster=r
        )
        ext, ret = silhouette_loss(s, lab, cfg)
        out.append((float(depth_loss(r, lab, cfg)), float(normal_loss(r, lab, cfg)), float(ext + ret)))
    out = np.array(out)
    assert out[0, 0] < 1e-3 and out[0, 1] < 0.05
    assert np.all(np.diff(out[:, :2], axis=0) > 0), out  # never cheaper further off the mask
    assert np.all(out[1:, 2] > out[0, 2] + 0.1), out
    assert (
        out[-1, 0] == pytest.approx(1.0)
        and out[-1, 1] == pytest.approx(2.0)
        and out[-1, 2] == pytest.approx(1.0)
    )
