"""The packed keypoint form: the DESIGN §4 arrays in 8 bytes per 2D keypoint instead of 12.

A packed file is still an ``.npz`` of uncompressed members (so its rows memory-map like a plain
``np.savez`` file's) with the same ``frame_index``, ``layout``, ``keypoints_3d`` and ``bbox`` keys;
only ``keypoints`` is replaced:

| key             | dtype, shape      | meaning                                                       |
| --------------- | ----------------- | ------------------------------------------------------------- |
| ``mvbench_packed`` | int () = 1     | marks the form and its version                                |
| ``xy_origin``   | float32 (T, 2)    | per frame: the floor of the smallest finite x and y, px       |
| ``xy_q``        | uint16 (T, 2, J)  | ``round((xy − origin) · 64)``; 65535 = NaN                    |
| ``xy_exact_rows`` | int64 (K,)      | frames whose offsets do not fit (span ≥ 1024 px, ±inf, far off the image) … |
| ``xy_exact``    | float32 (K, 2, J) | … stored exactly                                              |
| ``confidence``  | float32 (T, J)    | as written                                                    |

Precision: coordinates are on a 1/64 px grid, so each differs from the written float32 by at most
1/128 px = 0.0078 px (the offset is formed in float64, and the decoded origin + q/64 is exact in
float32 below 2^16 px); confidences, 3D keypoints and boxes are exact.
"""

from __future__ import annotations

import functools

import numpy as np
from jaxtyping import Float, Int

from mvbench._npz import NpzMembers, rows_of

PACKED_KEY = "mvbench_packed"
VERSION = 1
STEPS_PER_PX = 64
NAN_CODE = np.iinfo(np.uint16).max
MAX_ORIGIN_PX = 2.0 ** 16  # beyond it origin + q/64 would not be exact in float32
MAX_ERROR_PX = 0.5 / STEPS_PER_PX


def pack(keypoints: Float[np.ndarray, "frames joints 3"]) -> dict[str, np.ndarray]:
    """``[T, J, 3]`` float32 keypoints → the packed members (see the module docstring)."""
    k = np.ascontiguousarray(keypoints, dtype=np.float32)
    T, J = k.shape[:2]
    origin = np.empty((T, 2), np.float32)
    q = np.empty((T, 2, J), np.uint16)
    exact = np.empty(T, np.bool_)
    conf = np.empty((T, J), np.float32)
    if T:
        _pack_kernel()(k, origin, q, exact, conf)
    rows = np.flatnonzero(exact)
    xy_exact = np.ascontiguousarray(k[rows, :, :2].transpose(0, 2, 1))
    return {PACKED_KEY: np.array(VERSION), "xy_origin": origin, "xy_q": q,
            "xy_exact_rows": rows.astype(np.int64), "xy_exact": xy_exact, "confidence": conf}


@functools.cache
def _pack_kernel():
    """The encoder as one compiled pass over the frames (numpy needs ~10 passes and a transpose,
    which made writing slower than a plain ``np.savez``); compiled on first use, cached on disk."""
    import numba

    nan_code, steps, max_origin = NAN_CODE, float(STEPS_PER_PX), MAX_ORIGIN_PX

    @numba.njit(cache=True, nogil=True)
    def quantise(v, o, q, t, a, j):
        """One coordinate → its code; False when it cannot be coded (±inf, beyond the span)."""
        if np.isnan(v):
            q[t, a, j] = nan_code
            return True
        d = np.rint((np.float64(v) - o) * steps)  # exact in float64: the only error is the rounding
        if d >= 0.0 and d < nan_code:
            q[t, a, j] = np.uint16(d)
            return True
        q[t, a, j] = nan_code
        return False

    @numba.njit(cache=True, nogil=True)
    def kernel(k, origin, q, exact, conf):
        T, J = k.shape[0], k.shape[1]
        for t in range(T):
            lx, ly = np.inf, np.inf
            for j in range(J):  # NaN compares False: ignored
                if k[t, j, 0] < lx:
                    lx = k[t, j, 0]
                if k[t, j, 1] < ly:
                    ly = k[t, j, 1]
            ox = np.floor(lx) if np.isfinite(lx) else 0.0
            oy = np.floor(ly) if np.isfinite(ly) else 0.0
            origin[t, 0], origin[t, 1] = ox, oy
            ok = abs(ox) < max_origin and abs(oy) < max_origin
            for j in range(J):
                ok &= quantise(k[t, j, 0], ox, q, t, 0, j)
                ok &= quantise(k[t, j, 1], oy, q, t, 1, j)
                conf[t, j] = k[t, j, 2]
            exact[t] = not ok  # the frame is stored exactly

    return kernel


def unpack(z: NpzMembers, frames: Int[np.ndarray, " n"] | None = None, stride: int | None = None) -> dict[str, np.ndarray]:
    """The DESIGN §4 arrays of a packed file (only the rows of ``frames`` / on ``stride`` when
    given, see :func:`mvbench._npz.rows_of`), plus ``all_frame_index``."""
    if int(z.read(PACKED_KEY)) != VERSION:
        raise ValueError(f"packed keypoint form version {int(z.read(PACKED_KEY))} (this mvbench reads {VERSION})")
    fi = z.read("frame_index")
    rows = rows_of(fi, frames, stride)
    origin = z.read("xy_origin", rows)
    q = z.read("xy_q", rows)  # [T', 2, J]
    xy = q.astype(np.float32)
    xy *= np.float32(1.0 / STEPS_PER_PX)
    xy += origin[:, :, None]
    xy[q == NAN_CODE] = np.nan
    exact_rows = z.read("xy_exact_rows")
    if exact_rows.size:
        chosen = np.arange(len(fi)) if rows is None else rows
        pos = np.minimum(np.searchsorted(exact_rows, chosen), exact_rows.size - 1)
        hit = exact_rows[pos] == chosen
        if hit.any():
            xy[hit] = z.read("xy_exact", pos[hit])
    T, _, J = xy.shape
    keypoints = np.empty((T, J, 3), np.float32)
    keypoints[..., :2] = xy.transpose(0, 2, 1)
    keypoints[..., 2] = z.read("confidence", rows)
    raw = {"all_frame_index": fi, "frame_index": fi if rows is None else fi[rows], "layout": z.read("layout"),
           "keypoints": keypoints}
    for name in ("keypoints_3d", "bbox"):
        if name in z.names:
            raw[name] = z.read(name, rows)
    return raw
