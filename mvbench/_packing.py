"""The packed keypoint form: the DESIGN §4 arrays in 6 bytes per 2D keypoint instead of 12 and
6 bytes per 3D keypoint instead of 12.

A packed file is still an ``.npz`` of uncompressed members (so its rows memory-map like a plain
``np.savez`` file's) with the same ``frame_index``, ``layout`` and ``bbox`` keys; ``keypoints``
and ``keypoints_3d`` are replaced by:

| key             | dtype, shape      | meaning                                                       |
| --------------- | ----------------- | ------------------------------------------------------------- |
| ``mvbench_packed`` | int () = 2     | marks the form and its version                                |
| ``xy_origin``   | float32 (T, 2)    | per frame: the floor of the smallest finite x and y, px       |
| ``xy_q``        | uint16 (T, 2, J)  | ``round((xy − origin) · 64)``; 65535 = NaN                    |
| ``xy_exact_rows`` | int64 (K,)      | frames whose offsets do not fit (span ≥ 1024, ±inf, beyond ±2^16) … |
| ``xy_exact``    | float32 (K, 2, J) | … stored exactly                                              |
| ``confidence_q`` | uint16 (T, J)    | ``round(confidence · 65535)``, when every confidence is in [0, 1] … |
| ``confidence``  | float32 (T, J)    | … else the confidences as written                             |
| ``xyz_origin``, ``xyz_q``, ``xyz_exact_rows``, ``xyz_exact`` | as ``xy_*`` with 3 axes | ``keypoints_3d`` (mm), when given |

Precision: 2D and 3D coordinates are on a 1/64 grid (px, mm), so each differs from the written
float32 by at most 1/128 = 0.0078 (the offset is formed in float64, and the decoded origin + q/64
is exact in float32 below 2^16); confidences by at most 0.5/65535 = 7.7e-6 (0 and 1 exact); boxes
exact. Version 1 files (confidences and 3D stored as float32) are still read.
"""

from __future__ import annotations

import functools

import numpy as np
from jaxtyping import Float, Int

from mvbench._npz import NpzMembers, rows_of

PACKED_KEY = "mvbench_packed"
VERSION = 2
READS = (1, 2)
STEPS_PER_PX = 64  # also steps per mm for keypoints_3d
NAN_CODE = np.iinfo(np.uint16).max
MAX_ORIGIN_PX = 2.0 ** 16  # beyond it origin + q/64 would not be exact in float32
MAX_ERROR_PX = 0.5 / STEPS_PER_PX
CONF_STEPS = float(NAN_CODE)  # confidence 1 → 65535
MAX_ERROR_CONF = 0.5 / CONF_STEPS


def pack(keypoints: Float[np.ndarray, "frames joints 3"],
         keypoints_3d: Float[np.ndarray, "frames joints3 3"] | None = None) -> dict[str, np.ndarray]:
    """``[T, J, 3]`` float32 keypoints (and ``[T, J', 3]`` 3D keypoints) → the packed members
    (see the module docstring)."""
    k = np.ascontiguousarray(keypoints, dtype=np.float32)
    out = {PACKED_KEY: np.array(VERSION)}
    out.update(_quantise(k, 2, "xy"))
    conf_q = np.empty(k.shape[:2], np.uint16)
    if _confidence_kernel()(k, conf_q):
        out["confidence_q"] = conf_q
    else:  # some confidence outside [0, 1] or NaN: stored as written
        out["confidence"] = np.ascontiguousarray(k[..., 2])
    if keypoints_3d is not None:
        out.update(_quantise(np.ascontiguousarray(keypoints_3d, dtype=np.float32), 3, "xyz"))
    return out


def _quantise(k: np.ndarray, axes: int, prefix: str) -> dict[str, np.ndarray]:
    """The first ``axes`` channels of ``k [T, J, C]`` on the 1/64 grid: origin, codes and the
    frames stored exactly."""
    T, J = k.shape[:2]
    origin = np.empty((T, axes), np.float32)
    q = np.empty((T, axes, J), np.uint16)
    exact = np.empty(T, np.bool_)
    if T:
        _quantise_kernel()(k, origin, q, exact)
    rows = np.flatnonzero(exact)
    return {f"{prefix}_origin": origin, f"{prefix}_q": q, f"{prefix}_exact_rows": rows.astype(np.int64),
            f"{prefix}_exact": np.ascontiguousarray(k[rows, :, :axes].transpose(0, 2, 1))}


@functools.cache
def _quantise_kernel():
    """The encoder as one compiled pass over the frames (numpy needs ~10 passes and a transpose,
    which made writing slower than a plain ``np.savez``); compiled on first use, cached on disk."""
    import numba

    nan_code, steps, max_origin = NAN_CODE, float(STEPS_PER_PX), MAX_ORIGIN_PX

    @numba.njit(cache=True, nogil=True)
    def kernel(k, origin, q, exact):
        T, J, A = k.shape[0], k.shape[1], q.shape[1]
        lo = np.empty(A)
        for t in range(T):
            lo[:] = np.inf
            for j in range(J):  # NaN compares False: ignored
                for a in range(A):
                    if k[t, j, a] < lo[a]:
                        lo[a] = k[t, j, a]
            ok = True
            for a in range(A):
                o = np.floor(lo[a]) if np.isfinite(lo[a]) else 0.0
                origin[t, a] = o
                lo[a] = o
                ok &= abs(o) < max_origin
            for j in range(J):
                for a in range(A):
                    v = k[t, j, a]
                    if np.isnan(v):
                        q[t, a, j] = nan_code
                        continue
                    d = np.rint((np.float64(v) - lo[a]) * steps)  # exact in float64: the only error is the rounding
                    if d >= 0.0 and d < nan_code:
                        q[t, a, j] = np.uint16(d)
                    else:  # ±inf or beyond the span: the frame is stored exactly
                        q[t, a, j] = nan_code
                        ok = False
            exact[t] = not ok

    return kernel


@functools.cache
def _confidence_kernel():
    """Confidences ``k[..., 2]`` → ``round(c · 65535)`` in one compiled pass; False (codes
    unusable) as soon as one is outside [0, 1] or NaN."""
    import numba

    steps = CONF_STEPS

    @numba.njit(cache=True, nogil=True)
    def kernel(k, q):
        for t in range(k.shape[0]):
            for j in range(k.shape[1]):
                c = np.float64(k[t, j, 2])
                if not (c >= 0.0 and c <= 1.0):  # NaN fails both
                    return False
                q[t, j] = np.uint16(np.rint(c * steps))
        return True

    return kernel


def _decode(z: NpzMembers, prefix: str, rows: Int[np.ndarray, " n"] | None, n_frames: int) -> np.ndarray:
    """``[T', J, axes]`` float32 coordinates of the chosen rows from the ``prefix_*`` members."""
    origin = z.read(f"{prefix}_origin", rows)
    q = z.read(f"{prefix}_q", rows)  # [T', A, J]
    v = q.astype(np.float32)
    v *= np.float32(1.0 / STEPS_PER_PX)
    v += origin[:, :, None]
    v[q == NAN_CODE] = np.nan
    exact_rows = z.read(f"{prefix}_exact_rows")
    if exact_rows.size:
        chosen = np.arange(n_frames) if rows is None else rows
        pos = np.minimum(np.searchsorted(exact_rows, chosen), exact_rows.size - 1)
        hit = exact_rows[pos] == chosen
        if hit.any():
            v[hit] = z.read(f"{prefix}_exact", pos[hit])
    return v.transpose(0, 2, 1)


def unpack(z: NpzMembers, frames: Int[np.ndarray, " n"] | None = None, stride: int | None = None) -> dict[str, np.ndarray]:
    """The DESIGN §4 arrays of a packed file (only the rows of ``frames`` / on ``stride`` when
    given, see :func:`mvbench._npz.rows_of`), plus ``all_frame_index``."""
    version = int(z.read(PACKED_KEY))
    if version not in READS:
        raise ValueError(f"packed keypoint form version {version} (this mvbench reads {', '.join(map(str, READS))})")
    fi = z.read("frame_index")
    rows = rows_of(fi, frames, stride)
    xy = _decode(z, "xy", rows, len(fi))
    T, J, _ = xy.shape
    keypoints = np.empty((T, J, 3), np.float32)
    keypoints[..., :2] = xy
    if "confidence_q" in z.names:
        conf = z.read("confidence_q", rows).astype(np.float32)
        conf *= np.float32(1.0 / CONF_STEPS)
        keypoints[..., 2] = conf
    else:
        keypoints[..., 2] = z.read("confidence", rows)
    raw = {"all_frame_index": fi, "frame_index": fi if rows is None else fi[rows], "layout": z.read("layout"),
           "keypoints": keypoints}
    if "xyz_q" in z.names:
        raw["keypoints_3d"] = _decode(z, "xyz", rows, len(fi))
    elif "keypoints_3d" in z.names:
        raw["keypoints_3d"] = z.read("keypoints_3d", rows)
    if "bbox" in z.names:
        raw["bbox"] = z.read("bbox", rows)
    return raw
