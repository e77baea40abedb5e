"""Compiled counting passes of the per-recording scores (imported on first use; cached on disk).

Each replaces a chain of numpy temporaries (gathered joints, widened copies, masks) with one sweep
over cameras × frames × joints that reads the model's float32 arrays in place. The arithmetic is
numpy's, operation for operation (float64 differences, squares, one sum, a square root), so the
distances are bit for bit those of :func:`mvbench.metrics.reprojection_errors` and
:func:`mvbench.metrics.pck.pck_counts`; float sums stay with numpy (pairwise order), fed the same
values in the same order.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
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
