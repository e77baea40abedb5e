"""Decoders: a pose model's raw outputs → keypoints on its output grid, with confidences.

- Heatmaps ``[N, J, h, w]``: integer argmax, then sub-pixel refinement — ``dark`` (Zhang et al.,
  CVPR 2020: one Newton step on the log of the Gaussian-blurred heatmap, the second-order Taylor
  expansion about the maximum), ``quadratic`` (a parabola through the maximum and its two
  neighbours on each axis, clipped to ±½ px) or ``none``. Confidence = the heatmap's maximum.
- SimCC ``[N, J, W·r]`` and ``[N, J, H·r]`` (Li et al., ECCV 2022; RTMPose): argmax of each 1-D
  distribution; the grid is ``r`` (``split_ratio``) bins per input pixel. Confidence = the smaller
  of the two maxima (mmpose's ``get_simcc_maximum``).

Everything is vectorised over N × J. Confidences are clipped into [0, 1] (raw SimCC maxima can
exceed 1); a NaN output row gives NaN coordinates and confidence 0.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float


def decode_heatmap(
    heatmaps: Float[np.ndarray, "n joints h w"],
    refine: str = "dark",
    blur_sigma: float = 2.0,
) -> tuple[Float[np.ndarray, "n joints 2"], Float[np.ndarray, "n joints"]]:
    """``heatmaps [N, J, h, w]`` → ``(xy [N, J, 2] heatmap px, confidence [N, J])``.

    Args:
        refine: ``dark`` | ``quadratic`` | ``none``.
        blur_sigma: Gaussian blur (heatmap px) before DARK's log (mmpose blurs with an 11-px kernel,
            σ = 2, for 64×48 heatmaps; Sapiens' 256×192 heatmaps use a wider one).
    """
    # the maps stay in their own dtype (float32 from every runtime): only the 3×3 stencil's window
    # is taken to float64, so the cost does not grow with a copy of every heatmap
    hm = np.asarray(heatmaps)
    if hm.dtype.kind != "f":
        hm = hm.astype(np.float64)
    N, J, h, w = hm.shape
    flat = hm.reshape(N, J, -1)
    bad = ~np.isfinite(flat).all(axis=-1)
    if bad.any():
        flat = np.where(bad[..., None], -np.inf, flat)
    idx = np.argmax(flat, axis=-1)
    conf = np.take_along_axis(flat, idx[..., None], axis=-1)[..., 0].astype(np.float64)
    x, y = (idx % w).astype(np.float64), (idx // w).astype(np.float64)
    if refine == "dark":
        x, y = _dark(hm, x.astype(int), y.astype(int), blur_sigma)
    elif refine == "quadratic":
        x, y = _quadratic(hm, x.astype(int), y.astype(int))
    elif refine != "none":
        raise ValueError(f"unknown heatmap refinement {refine!r} (dark, quadratic, none)")
    xy = np.stack([x, y], axis=-1)
    xy[bad] = np.nan
    return xy, _confidence(conf, bad)


def decode_simcc(
    simcc_x: Float[np.ndarray, "n joints wr"],
    simcc_y: Float[np.ndarray, "n joints hr"],
) -> tuple[Float[np.ndarray, "n joints 2"], Float[np.ndarray, "n joints"]]:
    """``simcc_x [N, J, Wr]``, ``simcc_y [N, J, Hr]`` → ``(xy [N, J, 2] in SimCC bins, confidence [N, J])``."""
    sx, sy = np.asarray(simcc_x, dtype=np.float64), np.asarray(simcc_y, dtype=np.float64)
    bad = ~(np.isfinite(sx).all(axis=-1) & np.isfinite(sy).all(axis=-1))
    sx = np.where(bad[..., None], -np.inf, sx)
    sy = np.where(bad[..., None], -np.inf, sy)
    ix, iy = np.argmax(sx, axis=-1), np.argmax(sy, axis=-1)
    vx = np.take_along_axis(sx, ix[..., None], axis=-1)[..., 0]
    vy = np.take_along_axis(sy, iy[..., None], axis=-1)[..., 0]
    xy = np.stack([ix, iy], axis=-1).astype(np.float64)
    xy[bad] = np.nan
    return xy, _confidence(np.minimum(vx, vy), bad)


def output_to_input(
    xy: Float[np.ndarray, "*batch 2"],
    output_wh: tuple[float, float],
    input_wh: tuple[int, int],
    coords: str = "centre",
) -> Float[np.ndarray, "*batch 2"]:
    """Keypoints on the output grid (heatmap px or SimCC bins, ``[..., 2]``) → model-input px.

    ``centre``: bin ``i`` covers input ``[i·s, (i+1)·s]`` (s = input/output), so its centre is
    ``(i + ½)·s − ½``; ``mmpose``: ``i·s`` (MSRA heatmaps, SimCC); ``udp``: ``i·(W − 1)/(w − 1)``.
    """
    out = np.asarray(output_wh, dtype=np.float64)
    inp = np.asarray(input_wh, dtype=np.float64)
    if coords == "centre":
        return (xy + 0.5) * (inp / out) - 0.5
    if coords == "mmpose":
        return xy * (inp / out)
    if coords == "udp":
        return xy * ((inp - 1) / (out - 1))
    raise ValueError(f"unknown pixel convention {coords!r} (centre, mmpose, udp)")


def _confidence(value: np.ndarray, bad: np.ndarray) -> np.ndarray:
    c = np.clip(np.where(np.isfinite(value), value, 0.0), 0.0, 1.0)
    c[bad] = 0.0
    return c


def _neighbours(a: np.ndarray, x: np.ndarray, y: np.ndarray):
    """Values of ``a [N, J, h, w]`` at (x+dx, y+dy) for the 3×3 stencil, indices clamped to the edge."""
    N, J, h, w = a.shape
    n, j = np.meshgrid(np.arange(N), np.arange(J), indexing="ij")

    def at(dx, dy):
        return a[n, j, np.clip(y + dy, 0, h - 1), np.clip(x + dx, 0, w - 1)].astype(np.float64)

    return at


def _quadratic(hm, x, y):
    at = _neighbours(hm, x, y)
    c, l, r, u, d = at(0, 0), at(-1, 0), at(1, 0), at(0, -1), at(0, 1)
    ox = _parabola_offset(l, c, r)
    oy = _parabola_offset(u, c, d)
    w, h = hm.shape[-1], hm.shape[-2]
    ox = np.where((x > 0) & (x < w - 1), ox, 0.0)
    oy = np.where((y > 0) & (y < h - 1), oy, 0.0)
    return x + ox, y + oy


def _parabola_offset(a, b, c):
    den = a - 2 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (a - c) / den, 0.0)
    return np.clip(np.nan_to_num(off), -0.5, 0.5)


def _blurred_stencil(hm, x, y, sigma):
    """Log of the Gaussian-blurred heatmap on the 3×3 stencil around (x, y): ``[N, J, 3, 3]``.

    Only the window the stencil needs is blurred (zero padding outside the heatmap, like a
    constant-mode filter), so the cost does not grow with the heatmap size.
    """
    from numpy.lib.stride_tricks import sliding_window_view

    N, J, h, w = hm.shape
    r = max(int(np.ceil(3 * sigma)), 0) if sigma > 0 else 0
    off = np.arange(-1 - r, r + 2)
    n, j = np.arange(N)[:, None, None, None], np.arange(J)[None, :, None, None]
    rows = y[..., None, None] + off[:, None]
    cols = x[..., None, None] + off[None, :]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    patch = hm[n, j, np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)].astype(
        np.float64
    )  # [N, J, 2r + 3, 2r + 3]
    patch = np.where(inside & np.isfinite(patch), patch, 0.0)
    if r:
        g = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
        g /= g.sum()
        patch = sliding_window_view(patch, 2 * r + 1, axis=-1) @ g  # [N, J, 2r+3, 3]
        patch = sliding_window_view(patch, 2 * r + 1, axis=-2) @ g  # [N, J, 3, 3]
    return np.log(np.maximum(patch, 1e-10))


def _dark(hm, x, y, sigma):
    b = _blurred_stencil(hm, x, y, sigma)
    c = b[..., 1, 1]
    dx = 0.5 * (b[..., 1, 2] - b[..., 1, 0])
    dy = 0.5 * (b[..., 2, 1] - b[..., 0, 1])
    dxx = b[..., 1, 2] - 2 * c + b[..., 1, 0]
    dyy = b[..., 2, 1] - 2 * c + b[..., 0, 1]
    dxy = 0.25 * (b[..., 2, 2] - b[..., 0, 2] - b[..., 2, 0] + b[..., 0, 0])
    det = dxx * dyy - dxy * dxy
    w, h = hm.shape[-1], hm.shape[-2]
    ok = (det > 1e-12) & (dxx < 0) & (x > 0) & (x < w - 1) & (y > 0) & (y < h - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ox = -(dyy * dx - dxy * dy) / det
        oy = -(dxx * dy - dxy * dx) / det
    # a Newton step further than a pixel means the log-surface is not locally quadratic there
    ok &= (np.abs(ox) <= 1) & (np.abs(oy) <= 1)
    return x + np.where(ok, ox, 0.0), y + np.where(ok, oy, 0.0)
