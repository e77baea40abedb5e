"""Rasterizer and soft silhouette: exact plane depth, sphere normals, brute-force triangle ids,
finite-difference gradients of the depth loss, silhouette gradient direction."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax
import jax.numpy as jnp
import numpy as np

from distill.body import uv_sphere
from distill.losses import LossConfig, TeacherLabels, depth_loss, silhouette_loss
from distill.render import SilhouetteParams, rasterize, soft_silhouette

H, W = 48, 64
K = np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])


def grid_plane(n=16, half=800.0, z=1000.0, tilt=0.0):
    """A square of ``2n²`` triangles in the plane ``z = z0 + tilt·x``."""
    t = np.linspace(-half, half, n + 1)
    x, y = np.meshgrid(t, t)
    v = np.stack([x.ravel(), y.ravel(), z + tilt * x.ravel()], -1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    return v, f


def sphere(radius=200.0, centre=(0.0, 0.0, 1000.0), rings=24, around=48):
    v, f = uv_sphere(rings, around)
    return v * radius + np.asarray(centre), f


def pixel_rays():
    jj, ii = np.meshgrid(np.arange(W), np.arange(H))
    pix = np.stack([jj, ii, np.ones_like(jj)], -1).astype(float)
    return pix @ np.linalg.inv(K).T  # [H,W,3] rays with z = 1


def test_plane_depth_exact():
    v, f = grid_plane(tilt=0.3)
    r = jax.jit(rasterize, static_argnums=(3,))(
        jnp.asarray(v, jnp.float32), jnp.asarray(f), jnp.asarray(K, jnp.float32), (H, W)
    )
    rays = pixel_rays()
    z_true = 1000.0 / (1 - 0.3 * rays[..., 0])  # ray (x, y, 1)·z meets z = 1000 + 0.3 x
    assert bool(r.mask.all())
    np.testing.assert_allclose(np.asarray(r.depth), z_true, rtol=2e-6)
    n_true = np.array([-0.3, 0, 1]) / np.hypot(0.3, 1)
    n_true = -n_true  # facing the camera
    np.testing.assert_allclose(
        np.asarray(r.normals).reshape(-1, 3), np.broadcast_to(n_true, (H * W, 3)), atol=1e-5
    )


def test_sphere_normals_match_analytic():
    c = np.array([0.0, 0.0, 1000.0])
    v, f = sphere(centre=c)
    r = rasterize(jnp.asarray(v, jnp.float32), jnp.asarray(f), jnp.asarray(K, jnp.float32), (H, W))
    m = np.asarray(r.mask)
    rays = pixel_rays()[m]
    d = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    b = d @ c
    disc = b**2 - (c @ c - 200.0**2)
    assert (disc > 0).all()  # every rendered pixel's ray meets the analytic sphere
    p = d * (b - np.sqrt(disc))[:, None]
    n_true = (p - c) / 200.0
    cosang = np.sum(np.asarray(r.normals)[m] * n_true, -1)
    ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    assert np.median(ang) < 0.5 and ang.max() < 3.0
    # disc coverage ≈ analytic projected radius
    r_px = 60.0 * 200.0 / np.sqrt(1000.0**2 - 200.0**2)
    assert abs(m.sum() - np.pi * r_px**2) / (np.pi * r_px**2) < 0.03


def brute_force_ids(v, f):
    uv = v[:, :2] / v[:, 2:] @ K[:2, :2].T + K[:2, 2]
    jj, ii = np.meshgrid(np.arange(W), np.arange(H))
    p = np.stack([jj.ravel(), ii.ravel()], -1).astype(float)[:, None]  # [HW,1,2]
    a, b, c = [uv[f[:, k]][None] for k in range(3)]
    area = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )
    e = lambda p0, p1: (
        (p1[..., 0] - p0[..., 0]) * (p[..., 1] - p0[..., 1])
        - (p1[..., 1] - p0[..., 1]) * (p[..., 0] - p0[..., 0])
    )  # noqa: E731
    bary = np.stack([e(b, c), e(c, a), e(a, b)], -1) / area[..., None]
    inside = (bary >= -1e-9).all(-1)
    z = 1 / np.sum(bary / v[f][:, :, 2][None], -1)
    z = np.where(inside, z, np.inf)
    ids = np.where(np.isfinite(z.min(1)), z.argmin(1), -1)
    return ids.reshape(H, W), z.reshape(H, W, -1)


def test_triangle_ids_match_brute_force():
    # two overlapping spheres: occlusion between meshes and within each one
    v1, f1 = sphere(150.0, (-60.0, 0.0, 900.0), 10, 20)
    v2, f2 = sphere(180.0, (80.0, 20.0, 1100.0), 10, 20)
    v = np.concatenate([v1, v2])
    f = np.concatenate([f1, f2 + len(v1)])
    r = rasterize(jnp.asarray(v), jnp.asarray(f), jnp.asarray(K), (H, W), patch=32)
    ids = np.asarray(r.triangle)
    ref, zall = brute_force_ids(v, f)
    assert (ids >= 0).sum() > 400
    same = ids == ref
    # disagreements only where two triangles tie in depth (shared edges)
    ii, jj = np.nonzero(~same)
    assert same.mean() > 0.99
    if len(ii):
        assert (ids[ii, jj] >= 0).all()
        np.testing.assert_allclose(zall[ii, jj, ids[ii, jj]], zall[ii, jj, ref[ii, jj]], rtol=1e-6)


def test_degenerate_triangles_and_background_give_finite_gradients():
    v, f = sphere(150.0, (0.0, 0.0, 1000.0), 8, 16)
    v = np.concatenate([v, [[0, 0, 900.0], [0, 0, 900.0], [0, 0, 900.0]]])  # zero-area triangle in front
    f = np.concatenate([f, [[len(v) - 3, len(v) - 2, len(v) - 1]]])
    fa = jnp.asarray(f)

    @jax.jit
    def loss(vv):
        r = rasterize(vv, fa, jnp.asarray(K, jnp.float32), (H, W), patch=32)
        return (
            jnp.sum(r.depth)
            + jnp.sum(r.normals)
            + jnp.sum(soft_silhouette(vv, fa, jnp.asarray(K, jnp.float32), (H, W)))
        )

    g = jax.grad(loss)(jnp.asarray(v, jnp.float32))
    assert bool(jnp.all(jnp.isfinite(g)))
    assert float(jnp.abs(g[:-3]).sum()) > 0


def test_depth_loss_gradient_matches_finite_differences():
    with jax.enable_x64(True):
        v, f = sphere(150.0, (10.0, -5.0, 1000.0), 8, 16)
        vt, _ = sphere(160.0, (25.0, 5.0, 1010.0), 8, 16)
        Kj, fa = jnp.asarray(K), jnp.asarray(f)
        rt = rasterize(jnp.asarray(vt), fa, Kj, (H, W), patch=32)
        labels = TeacherLabels(
            jnp.zeros((308, 3)),
            3.0 * rt.depth - 100.0 + 0.01 * rt.depth**1.5,
            jnp.zeros((H, W, 3)),
            jnp.zeros((H, W), jnp.int32),
            rt.mask,
            jnp.asarray(1.0),
        )
        cfg = LossConfig()

        @jax.jit
        def loss(vv):
            return depth_loss(rasterize(vv, fa, Kj, (H, W), patch=32), labels, cfg)

        v0 = jnp.asarray(v)
        g = np.asarray(jax.grad(loss)(v0))
        rng = np.random.default_rng(0)
        picks = [
            (i, k)
            for i in rng.choice(np.nonzero(np.abs(g).sum(1) > 0)[0], 5, replace=False)
            for k in range(3)
        ]
        eps = 1e-4
        for i, k in picks:
            d = jnp.zeros_like(v0).at[i, k].set(eps)
            fd = (loss(v0 + d) - loss(v0 - d)) / (2 * eps)
            assert abs(float(fd) - g[i, k]) <= 1e-5 + 1e-3 * abs(g[i, k]), (i, k, float(fd), g[i, k])


def test_silhouette_gradient_moves_outline_toward_mask():
    v, f = sphere(150.0, (0.0, 0.0, 1000.0), 16, 32)
    vt, _ = sphere(150.0, (60.0, 0.0, 1000.0), 16, 32)
    Kj, fa = jnp.asarray(K, jnp.float32), jnp.asarray(f)
    mask = rasterize(jnp.asarray(vt, jnp.float32), fa, Kj, (H, W)).mask
    labels = TeacherLabels(
        jnp.zeros((308, 3)),
        jnp.zeros((H, W)),
        jnp.zeros((H, W, 3)),
        jnp.zeros((H, W), jnp.int32),
        mask,
        jnp.asarray(1.0),
    )
    cfg = LossConfig()

    @jax.jit
    def loss(shift):
        vv = jnp.asarray(v, jnp.float32) + shift
        s = soft_silhouette(vv, fa, Kj, (H, W), SilhouetteParams(sigma_px=1.5))
        return sum(silhouette_loss(s, labels, cfg))

    grad = jax.jit(jax.grad(loss))
    g = grad(jnp.zeros(3))
    assert float(g[0]) < 0  # moving right (toward the mask) lowers the loss
    assert abs(float(g[0])) > 10 * abs(float(g[1]))
    shift = jnp.zeros(3)
    for _ in range(20):
        shift = shift - 5e3 * grad(shift) * jnp.array([1.0, 1.0, 0.0])
    assert 30.0 < float(shift[0]) < 90.0 and abs(float(shift[1])) < 15.0
    assert float(loss(shift)) < float(loss(jnp.zeros(3)))


def test_soft_silhouette_covers_the_rendered_mask():
    v, f = sphere(200.0, (0.0, 0.0, 1000.0), 24, 48)
    Kj, fa = jnp.asarray(K, jnp.float32), jnp.asarray(f)
    r = rasterize(jnp.asarray(v, jnp.float32), fa, Kj, (H, W))
    s = np.asarray(
        soft_silhouette(jnp.asarray(v, jnp.float32), fa, Kj, (H, W), SilhouetteParams(sigma_px=1.5), raster=r)
    )
    m = np.asarray(r.mask)
    assert s.min() >= 0 and s.max() <= 1
    assert s[m].mean() > 0.9 and s[~m].mean() < 0.1


def test_back_faces_do_not_cover_the_silhouette():
    """A lone sheet (nothing occludes it, so the depth test passes everywhere) covers the soft
    silhouette when its winding faces the camera and not at all when it faces away; on a sphere
    with the depth tolerance opened wide, the culled back hemisphere adds nothing."""
    v, f = grid_plane(n=12, half=300.0)
    Kj = jnp.asarray(K, jnp.float32)
    va = jnp.asarray(v, jnp.float32)
    # grid_plane's winding: normal (b − a) × (c − a) along +z, away from the camera
    away = np.asarray(soft_silhouette(va, jnp.asarray(f), Kj, (H, W)))
    toward = np.asarray(soft_silhouette(va, jnp.asarray(f[:, ::-1]), Kj, (H, W)))
    no_cull = np.asarray(soft_silhouette(va, jnp.asarray(f), Kj, (H, W), SilhouetteParams(cull_back=False)))
    assert away.max() == 0.0
    assert toward.max() > 0.9 and toward.mean() > 0.3
    np.testing.assert_array_equal(no_cull, toward)
    # sphere: every vertex passes a 1 m depth tolerance; culling keeps only the front hemisphere's
    vs, fs = sphere(200.0, (0.0, 0.0, 1000.0), 24, 48)
    vsa, fsa = jnp.asarray(vs, jnp.float32), jnp.asarray(fs)
    from distill.render import vertex_normals

    front = np.sum(np.asarray(vertex_normals(vsa, fsa)) * vs, -1) < 0
    # the analytic front: n·v < 0 ⇔ in front of the camera's tangent circle (z < 960 mm)
    band = np.abs(vs[:, 2] - 960.0) < 10.0
    assert np.array_equal(front[~band], vs[~band, 2] < 960.0)
    wide = np.asarray(soft_silhouette(vsa, fsa, Kj, (H, W), SilhouetteParams(sigma_px=1.5, vis_tol_mm=1e3)))
    ref = np.asarray(
        soft_silhouette(
            vsa[front],
            jnp.asarray(_faces_within(fs, front)),
            Kj,
            (H, W),
            SilhouetteParams(sigma_px=1.5, vis_tol_mm=1e3, cull_back=False),
        )
    )
    np.testing.assert_allclose(wide, ref, atol=1e-6)


def _faces_within(faces, keep):
    """Faces whose three vertices are kept, re-indexed into the kept vertices."""
    idx = np.cumsum(keep) - 1
    sel = keep[faces].all(1)
    return idx[faces[sel]]


def test_lens_projection_matches_the_camera_model():
    """With ``lens = (K_full, dist)`` the renderer and CropCamera.project give OpenCV's full-image
    projection followed by the crop map (one projection, :func:`distill.crop.project_to_crop`), and
    the rasterized silhouette moves with the distortion."""
    import cv2

    from distill.crop import CropCamera
    from distill.render import project
    from mvbench.lens import pad_dist

    K_full = np.array([[1300.0, 0, 955.0], [0, 1302.0, 545.0], [0, 0, 1]])
    dist = pad_dist(np.array([-0.25, 0.1, 1e-3, -5e-4, -0.01]))
    crop = CropCamera.from_bbox(np.array([1200.0, 600.0, 1500.0, 1000.0]), K_full, size=(H, W))
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(200, 500, 200), rng.uniform(50, 350, 200), rng.uniform(1400, 1600, 200)], -1)
    full = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K_full, dist)[0].reshape(-1, 2)
    ref = crop.to_crop(full)  # OpenCV, then the crop's affine map
    np.testing.assert_allclose(crop.project(pts, dist), ref, atol=1e-9)
    uv, _ = project(jnp.asarray(pts), jnp.asarray(crop.K), lens=(jnp.asarray(K_full), jnp.asarray(dist)))
    np.testing.assert_allclose(np.asarray(uv), ref, atol=1e-4)  # float32
    with jax.enable_x64(True):
        uv64, _ = project(
            jnp.asarray(pts), jnp.asarray(crop.K), lens=(jnp.asarray(K_full), jnp.asarray(dist))
        )
        np.testing.assert_allclose(np.asarray(uv64), ref, atol=1e-9)
    assert np.abs(np.asarray(uv) - crop.project(pts)).max() > 1.0  # distortion moves crop px here
    v, f = sphere(120.0, (350.0, 200.0, 1500.0), 12, 24)
    lens = (jnp.asarray(K_full, jnp.float32), jnp.asarray(dist, jnp.float32))
    r_lens = rasterize(
        jnp.asarray(v, jnp.float32), jnp.asarray(f), jnp.asarray(crop.K, jnp.float32), (H, W), lens=lens
    )
    r_pin = rasterize(jnp.asarray(v, jnp.float32), jnp.asarray(f), jnp.asarray(crop.K, jnp.float32), (H, W))
    ys, xs = np.nonzero(np.asarray(r_lens.mask))
    c_pred = crop.project(np.array([[350.0, 200.0, 1500.0]]), dist)[0]
    assert np.hypot(xs.mean() - c_pred[0], ys.mean() - c_pred[1]) < 1.0
    assert (np.asarray(r_lens.mask) != np.asarray(r_pin.mask)).sum() > 20
