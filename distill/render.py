"""Differentiable z-buffer rasterizer and soft silhouette (JAX, CPU-friendly).

Design: each triangle covers a fixed ``patch × patch`` block of pixels anchored at the top-left
pixel centre of its bounding box; candidates are depth-tested with a scatter-min into the
z-buffer (``.at[].min``), looping over the patch rows to bound memory (never pixels × all
triangles). Triangles whose bounding box exceeds the patch are **clipped** to it — use a larger
``patch`` for coarse meshes (the procedural infant rig at 256 × 192 needs ≤ 8). Visibility (z-test
and triangle id) is detached; the winning triangle's perspective-correct barycentrics are then
recomputed per pixel from the vertices, so depth, normals and barycentrics carry gradients.
Degenerate (zero-area) triangles, triangles behind ``near_mm`` and background pixels use safe
denominators: their values are masked and their gradients are zero, never NaN.

Pixel convention: OpenCV, origin at the top-left pixel's centre; pixel ``(row i, col j)`` has its
centre at ``u = j, v = i``.

Lens: every function takes ``lens = (K_full [3,3], dist [8])`` or ``None``. With a lens the
vertices go through the full camera's OpenCV distortion (:mod:`mvbench.lens`, the one lens model)
and then the crop's intrinsics (the crop is an affine map of the full image, so ``K_crop`` applied
to the distorted normalised coordinates is the full projection followed by the crop; ``K_full``
itself only sets the crop's scale for the losses); the rasterizer then fills straight-edged
triangles between the distorted vertices (a piecewise-linear approximation of the curved image of
each triangle, exact at its vertices). ``None`` is the pinhole ``K_crop`` (frames assumed
undistorted).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from distill.crop import project_to_crop

_AREA_EPS = 1e-9

#: ``(K_full [3,3], dist [8])``: the full camera a crop was cut from (module docstring)
Lens = tuple[Float[Array, "3 3"], Float[Array, " 8"]]


class Raster(NamedTuple):
    """Rasterizer output for one image.

    Attributes:
        depth: ``[H,W]`` camera z in mm (0 on background).
        normals: ``[H,W,3]`` unit interpolated vertex normals, camera frame, facing the camera (0 bg).
        triangle: ``[H,W]`` int32 triangle id, −1 on background.
        mask: ``[H,W]`` bool foreground.
        bary: ``[H,W,3]`` perspective-correct barycentric coordinates (0 bg).
    """

    depth: jax.Array
    normals: jax.Array
    triangle: jax.Array
    mask: jax.Array
    bary: jax.Array


def project(
    vertices: Float[Array, "V 3"], K: Float[Array, "3 3"], near_mm: float = 1.0, lens: Lens | None = None
) -> tuple[Float[Array, "V 2"], Float[Array, " V"]]:
    """``[V,3]`` camera-frame mm → (``uv [V,2]`` crop px, ``z [V]`` clamped to ``near_mm``).

    ``K`` is the crop's intrinsics; ``lens = (K_full, dist)`` adds the full camera's distortion
    (module docstring). The projection is :func:`distill.crop.project_to_crop` (the lens model of
    :mod:`mvbench.lens`), the same one :meth:`distill.crop.CropCamera.project` runs."""
    z = jnp.maximum(vertices[:, 2], near_mm)
    points = jnp.concatenate([vertices[:, :2], z[:, None]], axis=1)
    return project_to_crop(points, K, None if lens is None else lens[1], xp=jnp), z


def _edge_bary(uv, p):
    """Screen-space barycentrics of points ``p [...,2]`` in triangles ``uv [...,3,2]`` and signed area."""
    a, b, c = uv[..., 0, :], uv[..., 1, :], uv[..., 2, :]
    area = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )
    safe = jnp.where(jnp.abs(area) > _AREA_EPS, area, 1.0)

    def e(p0, p1):
        return (p1[..., 0] - p0[..., 0]) * (p[..., 1] - p0[..., 1]) - (p1[..., 1] - p0[..., 1]) * (
            p[..., 0] - p0[..., 0]
        )

    bary = jnp.stack([e(b, c), e(c, a), e(a, b)], -1) / safe[..., None]
    return bary, area


def _visibility(uv, z, faces, valid, size, patch):
    """Detached z-test → ``[H·W]`` triangle id (−1 background)."""
    H, W = size
    F = faces.shape[0]
    tuv, tz = uv[faces], z[faces]  # [F,3,2], [F,3]
    x0 = jnp.clip(jnp.ceil(tuv[..., 0].min(-1)), 0, W - 1).astype(jnp.int32)
    y0 = jnp.clip(jnp.ceil(tuv[..., 1].min(-1)), 0, H - 1).astype(jnp.int32)
    x1 = jnp.floor(tuv[..., 0].max(-1)).astype(jnp.int32)
    y1 = jnp.floor(tuv[..., 1].max(-1)).astype(jnp.int32)
    dx = jnp.arange(patch, dtype=jnp.int32)
    tid = jnp.arange(F, dtype=jnp.int32)

    def candidates(dy):
        px = x0[:, None] + dx[None]  # [F,P]
        py = jnp.broadcast_to((y0 + dy)[:, None], px.shape)
        ok = valid[:, None] & (px <= x1[:, None]) & (py <= y1[:, None]) & (px < W) & (py < H)
        p = jnp.stack([px, py], -1).astype(uv.dtype)
        bary, _ = _edge_bary(tuv[:, None], p)
        inside = ok & jnp.all(bary >= -1e-6, -1)
        inv_z = jnp.sum(bary / tz[:, None, :], -1)
        depth = jnp.where(inside, 1.0 / jnp.where(inside, inv_z, 1.0), jnp.inf)
        flat = jnp.where(inside, py * W + px, H * W)
        return flat.ravel(), depth.ravel()

    def zpass(dy, zbuf):
        flat, depth = candidates(dy)
        return zbuf.at[flat].min(depth, mode="drop")

    zbuf = jax.lax.fori_loop(0, patch, zpass, jnp.full(H * W, jnp.inf, uv.dtype))

    def idpass(dy, ids):
        flat, depth = candidates(dy)
        win = jnp.isfinite(depth) & (depth <= zbuf[jnp.minimum(flat, H * W - 1)])
        return ids.at[flat].max(
            jnp.where(win, jnp.broadcast_to(tid[:, None], (F, patch)).ravel(), -1), mode="drop"
        )

    return jax.lax.fori_loop(0, patch, idpass, jnp.full(H * W, -1, jnp.int32))


def vertex_normals(vertices: Float[Array, "V 3"], faces: Int[Array, "F 3"]) -> Float[Array, "V 3"]:
    """``[V,3]`` area-weighted unit vertex normals (faces' winding sets the side; safe at 0)."""
    v = vertices[faces]
    n = jnp.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    acc = jnp.zeros_like(vertices).at[faces.ravel()].add(jnp.repeat(n, 3, axis=0))
    return acc / jnp.sqrt(jnp.maximum(jnp.sum(acc * acc, -1, keepdims=True), 1e-20))


def rasterize(
    vertices: Float[Array, "V 3"],
    faces: Int[Array, "F 3"],
    K: Float[Array, "3 3"],
    size: tuple[int, int],
    *,
    patch: int = 16,
    near_mm: float = 1.0,
    lens: Lens | None = None,
) -> Raster:
    """Rasterize a triangle mesh into an ``size = (H, W)`` image.

    Args:
        vertices: ``[V,3]`` camera frame, mm; faces: ``[F,3]`` int; K: ``[3,3]`` pinhole intrinsics
            (of the crop); size: static ``(H, W)``; patch: static max triangle footprint in px;
            lens: ``(K_full, dist)`` or None (module docstring).

    Returns:
        :class:`Raster`. Differentiable in ``vertices`` (and ``K``) through depth/normals/bary.
    """
    H, W = size
    uv, z = project(vertices, K, near_mm, lens)
    uv_d, z_d = jax.lax.stop_gradient(uv), jax.lax.stop_gradient(z)
    _, area = _edge_bary(uv_d[faces], jnp.zeros(2, uv.dtype))
    valid = jnp.all(jax.lax.stop_gradient(vertices)[faces][..., 2] > near_mm, -1) & (jnp.abs(area) > 1e-6)
    tri = _visibility(uv_d, z_d, faces, valid, size, patch)
    mask = tri >= 0
    f = faces[jnp.maximum(tri, 0)]  # [HW,3]
    jj, ii = jnp.meshgrid(jnp.arange(W), jnp.arange(H))
    pix = jnp.stack([jj.ravel(), ii.ravel()], -1).astype(uv.dtype)
    b_scr, _ = _edge_bary(uv[f], pix)
    b_scr = jnp.where(mask[:, None], b_scr, 1.0 / 3)
    w = b_scr / z[f]
    inv_z = jnp.sum(w, -1)
    inv_z = jnp.where(mask & (inv_z > 0), inv_z, 1.0)
    bary = w / inv_z[:, None]
    depth = 1.0 / inv_z
    vn = vertex_normals(vertices, faces)
    n = jnp.einsum("pk,pkd->pd", bary, vn[f])
    n = n / jnp.sqrt(jnp.maximum(jnp.sum(n * n, -1, keepdims=True), 1e-20))
    # the point itself is the view ray (camera at the origin): face the camera ⇔ n·p < 0
    p = jnp.einsum("pk,pkd->pd", bary, vertices[f])
    flip = jax.lax.stop_gradient(jnp.sum(n * p, -1) > 0)
    n = jnp.where(flip[:, None], -n, n)
    m = mask[:, None]
    return Raster(
        depth=jnp.where(mask, depth, 0.0).reshape(H, W),
        normals=jnp.where(m, n, 0.0).reshape(H, W, 3),
        triangle=tri.reshape(H, W),
        mask=mask.reshape(H, W),
        bary=jnp.where(m, bary, 0.0).reshape(H, W, 3),
    )


@dataclasses.dataclass(frozen=True)
class SilhouetteParams:
    """Settings of :func:`soft_silhouette`: plain Python numbers, static under ``jax.jit`` (hashable,
    so a jitted function may take one as a static argument).

    Attributes:
        sigma_px: the Gaussian kernel's standard deviation, crop px.
        vis_tol_mm: how far behind the z-buffer a vertex still counts as visible, mm.
        cull_back: leave out back-facing vertices (area-weighted normal away from the camera).
        patch: the rasterizer's max triangle footprint, px (used only when no ``raster`` is given).
        near_mm: the near plane, mm (camera z).
    """

    sigma_px: float = 2.0
    vis_tol_mm: float = 15.0
    cull_back: bool = True
    patch: int = 16
    near_mm: float = 1.0


def soft_silhouette(
    vertices: Float[Array, "V 3"],
    faces: Int[Array, "F 3"],
    K: Float[Array, "3 3"],
    size: tuple[int, int],
    params: SilhouetteParams = SilhouetteParams(),
    *,
    raster: Raster | None = None,
    lens: Lens | None = None,
) -> Float[Array, "H W"]:
    """Soft coverage ``[H,W]`` in [0, 1]: max over visible mesh vertices of Gaussian kernels.

    A vertex is visible (a hard, detached test) when it is used by a face, in front of ``near_mm``,
    **front-facing** (``cull_back``: its area-weighted normal, whose side the faces' winding sets,
    points toward the camera, ``n · v < 0``) and not more than ``vis_tol_mm`` behind the z-buffer at
    its pixel (or its pixel is background / outside the image). Each kernel is splatted over a
    ``(2⌈3σ⌉+1)²`` window with a scatter-max; the value is differentiable in the vertex's projected
    position. ``params``: :class:`SilhouetteParams`; ``raster``: the mesh's :func:`rasterize` output
    (None: rasterized here, with ``params.patch``); ``lens``: module docstring.
    """
    sigma_px, vis_tol_mm, near_mm = params.sigma_px, params.vis_tol_mm, params.near_mm
    H, W = size
    if raster is None:
        raster = rasterize(vertices, faces, K, size, patch=params.patch, near_mm=near_mm, lens=lens)
    uv, z = project(vertices, K, near_mm, lens)
    V = vertices.shape[0]
    used = jnp.zeros(V, bool).at[faces.ravel()].set(True)
    uvd = jax.lax.stop_gradient(uv)
    c = jnp.round(uvd).astype(jnp.int32)
    inimg = (c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)
    zb = jax.lax.stop_gradient(raster.depth)[jnp.clip(c[:, 1], 0, H - 1), jnp.clip(c[:, 0], 0, W - 1)]
    zv = jax.lax.stop_gradient(vertices[:, 2])
    visible = used & (zv > near_mm) & (~inimg | (zb <= 0) | (zv <= zb + vis_tol_mm))
    if params.cull_back:
        vd = jax.lax.stop_gradient(vertices)
        visible = visible & (jnp.sum(vertex_normals(vd, faces) * vd, -1) < 0)
    r = int(np.ceil(3 * sigma_px))
    o = jnp.arange(-r, r + 1)
    ox, oy = [a.ravel() for a in jnp.meshgrid(o, o)]
    px, py = c[:, 0:1] + ox[None], c[:, 1:2] + oy[None]  # [V,(2r+1)²]
    d2 = (px - uv[:, 0:1]) ** 2 + (py - uv[:, 1:2]) ** 2
    val = jnp.where(visible[:, None], jnp.exp(-d2 / (2 * sigma_px**2)), 0.0)
    ok = (px >= 0) & (px < W) & (py >= 0) & (py < H)
    flat = jnp.where(ok, py * W + px, H * W)
    return jnp.zeros(H * W, vertices.dtype).at[flat.ravel()].max(val.ravel(), mode="drop").reshape(H, W)


def to_teacher_normals(
    normals: Float[Array, "*batch 3"], transform: Float[Array, "3 3"] | tuple[tuple[float, float, float], ...]
) -> Float[Array, "*batch 3"]:
    """Map camera-frame normals ``[...,3]`` into a teacher's convention: ``n' = transform @ n``
    (e.g. ``diag(1, −1, −1)`` for an x-right, y-up, z-toward-viewer convention)."""
    return jnp.einsum("ij,...j->...i", jnp.asarray(transform, normals.dtype), normals)
