"""Compiled passes of the per-recording scores (imported on first use; cached on disk).

:func:`project_pinhole` is the lens model's projection compiled from :mod:`mvbench.lens`'s own
functions (:func:`mvbench.metrics.reprojection.counts_kernels` loads this module and recompiles it
when that file changes); :func:`to_camera` is ``Camera.world_to_camera`` in numpy einsum's
summation order (used by :func:`mvbench.metrics.reprojection.rig_to_camera`; the tests compare it with numpy).
The counting passes replace a chain of numpy temporaries (gathered joints, widened copies, masks)
with one sweep over cameras × frames × joints that reads the model's float32 arrays in place. The
arithmetic is numpy's, operation for operation (float64 differences, squares, one sum, a square
root), so the distances are bit for bit those of :func:`mvbench.metrics.reprojection_errors` and
:func:`mvbench.metrics.pck.pck_counts`; float sums stay with numpy (pairwise order), fed the same
values in the same order.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench import lens
from mvbench._numba import OPT  # IEEE division (a point at z = 0 → inf / NaN, as numpy)

_distort = nb.njit(**OPT)(lens.distort_xy)
_to_pixels = nb.njit(**OPT)(lens.to_pixels)


@nb.njit(**OPT)
def to_camera(P, R, t, out):
    """World points ``P [N, 3]`` (float32 or float64) → ``out [C, N, 3]`` camera frames mm, ``R [C, 3, 3]``,
    ``t [C, 3]``: each coordinate summed in the order numpy's ``einsum("ij,...j->...i", R, P) + t``
    sums it on contiguous float64 input with two-lane vectors (``(R₀x + R₂z) + R₁y``, then ``+ t``), so
    the values match numpy's to the last bit where numpy sums so (the tests allow a rounding's difference)."""
    for c in range(R.shape[0]):
        for q in range(P.shape[0]):
            x, y, z = np.float64(P[q, 0]), np.float64(P[q, 1]), np.float64(P[q, 2])
            for i in range(3):
                out[c, q, i] = ((R[c, i, 0] * x + R[c, i, 2] * z) + R[c, i, 1] * y) + t[c, i]


@nb.njit(**OPT)
def project_pinhole(pc, K, d, out):
    """:func:`mvbench.lens.project_camera_frame` (OpenCV's pinhole model) of camera-frame points
    ``pc [N, 3]`` mm → ``out [N, 2]`` px, through the same functions (``d``: the 8 padded terms)."""
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    for i in range(pc.shape[0]):
        x = pc[i, 0] / pc[i, 2]
        y = pc[i, 1] / pc[i, 2]
        xd, yd = _distort(x, y, d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7])
        out[i, 0], out[i, 1] = _to_pixels(xd, yd, fx, fy, cx, cy, skew)


@nb.njit(**OPT)
def multiview_counts(proj, kp, joints, gate, d5, d10, sel, zeroed, counts):
    """Reprojection error and GC counts of detections ``kp [C, T, Jm, ≥3]`` (float32 or float64;
    the columns ``joints [J]``) against the projections ``proj [C, T, J, 2]`` px.

    A detection is gated where its x, y are finite and its confidence (NaN: 0) is > ``gate``.
    Writes ``sel`` (the errors of the gated detections with a finite error, in C order: its first
    ``n`` entries, ``n`` returned), ``zeroed [C, T·J]`` (those errors, 0 elsewhere) and
    ``counts [C, 4]``: gated, reprojected (gated with a finite error), hits < ``d5``, hits < ``d10``.
    """
    C, T, J = proj.shape[0], proj.shape[1], proj.shape[2]
    n = 0
    for c in range(C):
        g = 0
        r = 0
        h5 = 0
        h10 = 0
        for t in range(T):
            for i in range(J):
                k = t * J + i
                x = np.float64(kp[c, t, joints[i], 0])
                y = np.float64(kp[c, t, joints[i], 1])
                conf = np.float64(kp[c, t, joints[i], 2])
                zeroed[c, k] = 0.0
                if not (np.isfinite(x) and np.isfinite(y)):
                    continue
                if not conf > gate:  # NaN confidence: 0, never above a gate ≥ 0
                    if not (np.isnan(conf) and 0.0 > gate):
                        continue
                g += 1
                dx = proj[c, t, i, 0] - x
                dy = proj[c, t, i, 1] - y
                e = np.sqrt(dx * dx + dy * dy)
                if np.isfinite(e):
                    r += 1
                    sel[n] = e
                    n += 1
                    zeroed[c, k] = e
                if e < d5:
                    h5 += 1
                if e < d10:
                    h10 += 1
        counts[c, 0] = g
        counts[c, 1] = r
        counts[c, 2] = h5
        counts[c, 3] = h10
    return n


@nb.njit(**OPT)
def pck_hits(pred, src, ref, dst, radii, gate, hits, counted):
    """PCK counts of ``pred[..., src, :2]`` against ``ref[..., dst, :]`` pooled over the leading
    axes: ``pred [N, Jp, ≥2]``, ``ref [N, Jr, 3]`` (float32 or float64), ``src, dst [K]`` the
    paired columns. A reference keypoint counts where its x, y are finite and its confidence
    ≥ ``gate``; a hit is distance ≤ radius (a NaN prediction never hits). Adds into
    ``hits [R, K]`` and ``counted [K]``."""
    N, K, R = ref.shape[0], src.shape[0], radii.shape[0]
    for q in range(N):
        for k in range(K):
            rx = np.float64(ref[q, dst[k], 0])
            ry = np.float64(ref[q, dst[k], 1])
            rc = np.float64(ref[q, dst[k], 2])
            if not (np.isfinite(rx) and np.isfinite(ry) and rc >= gate):
                continue
            counted[k] += 1
            dx = np.float64(pred[q, src[k], 0]) - rx
            dy = np.float64(pred[q, src[k], 1]) - ry
            d = np.sqrt(dx * dx + dy * dy)
            for m in range(R):
                if d <= radii[m]:
                    hits[m, k] += 1
