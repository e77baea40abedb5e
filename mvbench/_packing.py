"""The packed keypoint form: a keypoint file's arrays on a fixed grid as uint16 codes, entropy-coded in
chunks of frames (version 3: ~5 bytes per 2D keypoint of synthetic detections instead of 12).

A packed file is still an ``.npz`` (``np.load`` reads it) with the same ``frame_index``, ``layout``
and ``bbox`` keys; its members are stored uncompressed except, in version 3, the small
``DEFLATED`` ones (frame numbers and origins: 3–5 kB per 400 frames, a third of it deflated).
``keypoints`` and ``keypoints_3d`` are replaced by:

| key             | dtype, shape      | meaning                                                       |
| --------------- | ----------------- | ------------------------------------------------------------- |
| ``mvbench_packed`` | int () = 3     | marks the form and its version                                |
| ``chunk_frames`` | int ()           | frames per entropy-coded chunk (the last one may be shorter)  |
| ``xy_origin``   | float32 (T, 2)    | per frame: the floor of the smallest finite x and y, px       |
| ``xy_qz``       | uint8 (B,)        | codes ``round((xy − origin) · 64)`` (65535 = NaN) ``[T, 2, J]`` … |
| ``xy_qz_ends``  | int64 (2·chunks,) | … as zstd frames, two per chunk (low, high bytes): their ends |
| ``xy_qz_shape`` | int64 (3,)        | ``(T, 2, J)``                                                 |
| ``xy_exact_rows`` | int64 (K,)      | frames whose offsets do not fit (span ≥ 1024, ±inf, beyond ±2^16) … |
| ``xy_exact``    | float32 (K, 2, J) | … stored exactly                                              |
| ``confidence_qz`` (+ ``_ends``, ``_shape``) | as ``xy_qz`` | ``round(confidence · 65535)`` ``[T, J]``, all in [0, 1] … |
| ``confidence``  | float32 (T, J)    | … else the confidences as written                             |
| ``xyz_origin``, ``xyz_qz`` (+ ``_ends``, ``_shape``), ``xyz_exact*`` | as ``xy_*``, 3 axes | ``keypoints_3d`` (mm), if given |
| ``people``      | int (), optional  | several people per frame: ``P``; the members above then hold ``P · J`` keypoints per frame, person by person |

The entropy stage is lossless (the codes decode bit for bit): within a chunk each coordinate code
becomes its frame-to-frame difference of the absolute position ``code + 64 · origin`` (modulo
2^16, the first frame of a chunk as it is), confidences stay as they are; then the low and the
high bytes of the chunk's codes go through zstd as two frames (one Huffman table each: the low
bytes are nearly uniform, the high bytes few), each frame with its content checksum (the members
are memory-mapped, so the zip CRC is never checked: a damaged byte is an error, not other
coordinates). A read of some frames decodes only the chunks holding them.

Precision: 2D and 3D coordinates are on a 1/64 grid (px, mm), so each differs from the written
float32 by at most 1/128 = 0.0078 (the offset is formed in float64, and the decoded origin + q/64
is exact in float32 below 2^16); confidences by at most 0.5/65535 = 7.7e-6 (0 and 1 exact); boxes
exact. Version 2 files (the same codes as plain uint16 members ``xy_q``, ``confidence_q``,
``xyz_q``) and version 1 files (confidences and 3D stored as float32) are still read, and
:func:`pack` still writes version 2 when asked.
"""

from __future__ import annotations

import functools

import numpy as np
from jaxtyping import Float, Int

from mvbench._npz import NpzMembers, rows_of
from mvbench._numba import PYTHON_ERRORS

PACKED_KEY = "mvbench_packed"
VERSION = 3
READS = (1, 2, 3)
CHUNK_FRAMES = 50  # frames per entropy-coded chunk: a contiguous read of a few frames decodes one or two
ZSTD_LEVEL = 1  # on the demo's detections levels 3–9 were no smaller, 19 ~4 % smaller at ~40× the time
DEFLATED = (
    "frame_index",
    "xy_origin",
    "xyz_origin",
)  # version 3: members zip-deflated (written by the caller)
STEPS_PER_PX = 64  # also steps per mm for keypoints_3d
NAN_CODE = np.iinfo(np.uint16).max
MAX_ORIGIN_PX = 2.0**16  # beyond it origin + q/64 would not be exact in float32
MAX_ERROR_PX = 0.5 / STEPS_PER_PX
CONF_STEPS = float(NAN_CODE)  # confidence 1 → 65535
MAX_ERROR_CONF = 0.5 / CONF_STEPS


def pack(
    keypoints: Float[np.ndarray, "frames joints 3"],
    keypoints_3d: Float[np.ndarray, "frames joints3 3"] | None = None,
    version: int = VERSION,
) -> dict[str, np.ndarray]:
    """``[T, J, 3]`` float32 keypoints (and ``[T, J', 3]`` 3D keypoints) → the packed members
    (see the module docstring); ``version`` 2 leaves the codes as plain uint16 members."""
    if version not in (2, 3):
        raise ValueError(f"pack writes versions 2 and 3, not {version}")
    k = np.ascontiguousarray(keypoints, dtype=np.float32)
    out = {PACKED_KEY: np.array(version)}
    if k.ndim == 4:  # several people: person by person along the joint axis
        out["people"] = np.array(k.shape[1])
        k = k.reshape(k.shape[0], -1, 3)
        if keypoints_3d is not None:
            keypoints_3d = np.asarray(keypoints_3d).reshape(k.shape[0], -1, 3)
    if version == 3:
        out["chunk_frames"] = np.array(CHUNK_FRAMES)
    out.update(_quantise(k, 2, "xy", version))
    conf_q = np.empty(k.shape[:2], np.uint16)
    if _confidence_kernel()(k, conf_q):
        out.update(_codes_members("confidence_q", conf_q, None) if version == 3 else {"confidence_q": conf_q})
    else:  # some confidence outside [0, 1] or NaN: stored as written
        out["confidence"] = np.ascontiguousarray(k[..., 2])
    if keypoints_3d is not None:
        out.update(_quantise(np.ascontiguousarray(keypoints_3d, dtype=np.float32), 3, "xyz", version))
    return out


def _codes_members(name: str, q: np.ndarray, origin: np.ndarray | None) -> dict[str, np.ndarray]:
    """The version 3 members ``{name}z``, ``{name}z_ends``, ``{name}z_shape`` of codes ``q [T, ...]``
    (``origin [T, A]`` for coordinate codes ``[T, A, J]``: delta-coded over frames)."""
    import zstandard

    T = q.shape[0]
    d = q.reshape(T, int(np.prod(q.shape[1:], dtype=np.int64)))
    if origin is not None:  # the absolute positions modulo 2^16, differenced over frames within a chunk
        w = d + np.repeat(_origin_codes(origin), q.shape[2], axis=1)  # uint16 arithmetic wraps
        d = w.copy()
        d[1:] -= w[:-1]
        d[::CHUNK_FRAMES] = w[::CHUNK_FRAMES]
    planes = d.astype("<u2", copy=False).view(np.uint8).reshape(T, d.shape[1], 2)  # [..., 0]: the low bytes
    cctx = zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_checksum=True)  # a damaged frame fails to decode
    blobs = [
        cctx.compress(np.ascontiguousarray(planes[s : s + CHUNK_FRAMES, :, b]))  # a Huffman table per plane
        for s in range(0, T, CHUNK_FRAMES)
        for b in (0, 1)
    ]
    ends = np.cumsum([len(b) for b in blobs], dtype=np.int64)
    return {
        f"{name}z": np.frombuffer(b"".join(blobs), np.uint8),
        f"{name}z_ends": ends,
        f"{name}z_shape": np.array(q.shape, np.int64),
    }


def _origin_codes(origin: np.ndarray) -> np.ndarray:
    """``[T, A]`` origins → ``64 · origin`` modulo 2^16 as uint16 (0 where the origin is not a
    grid origin; any fixed function of the stored origins would do, the codec only needs it the
    same both ways)."""
    o = np.where(np.abs(origin) < MAX_ORIGIN_PX, origin, 0.0).astype(np.int64) * STEPS_PER_PX
    return (o & 0xFFFF).astype(np.uint16)


def _read_codes(
    z: NpzMembers, name: str, rows: Int[np.ndarray, " n"] | None, origin: np.ndarray | None
) -> np.ndarray:
    """The codes ``{name}`` (plain member, version 2) or ``{name}z`` (version 3) of the chosen
    rows; ``origin`` are those rows' origins (coordinate codes only). Only the chunks holding the
    rows are decoded."""
    if name in z.names:
        return z.read(name, rows)
    import zstandard

    shape = tuple(int(n) for n in z.read(f"{name}z_shape"))
    T, M = shape[0], int(np.prod(shape[1:], dtype=np.int64))
    chunk = int(z.read("chunk_frames"))
    blob, ends = z.array(f"{name}z"), z.read(f"{name}z_ends")  # two frames per chunk: low, high bytes
    if (
        chunk < 1
        or ends.shape != (2 * -(-T // chunk),)
        or (len(ends) and not 0 <= ends.min() <= ends[-1] == len(blob))
    ):
        raise ValueError(
            f"member {name}z_ends does not fit {T} frames in chunks of {chunk} and {len(blob)} bytes"
        )
    starts = np.concatenate([[0], ends[:-1]])
    want = np.arange(T) if rows is None else np.asarray(rows, np.int64)
    order = np.argsort(want, kind="stable")  # rows_of gives them sorted; any order is served
    out = np.empty((len(want), M), np.uint16)
    dctx = zstandard.ZstdDecompressor()
    which = want[order] // chunk
    bounds = np.searchsorted(which, np.arange(which[-1] + 2)) if len(want) else np.zeros(1, np.int64)
    for c in np.unique(which):
        n = min(chunk, T - c * chunk)
        planes = []
        for i in (2 * c, 2 * c + 1):  # low bytes, high bytes
            try:
                raw = dctx.decompress(blob[starts[i] : ends[i]], max_output_size=n * M)
            except zstandard.ZstdError as exc:
                raise ValueError(f"member {name}z, chunk {c}: {exc}") from None
            if len(raw) != n * M:
                raise ValueError(f"member {name}z, chunk {c}: {len(raw)} bytes decoded, {n * M} expected")
            planes.append(np.frombuffer(raw, np.uint8).reshape(n, M))
        sel = order[bounds[c] : bounds[c + 1]]
        _assemble_kernel()(planes[0], planes[1], origin is not None, want[sel] - c * chunk, sel, out)
    if origin is not None:
        out -= np.repeat(_origin_codes(origin), shape[2], axis=1)
    return out.reshape((len(want),) + shape[1:])


@functools.cache
def _assemble_kernel():
    """One chunk's byte planes → its codes (running wrapping sums for delta-coded ones), the rows
    ``local`` (ascending, frame positions in the chunk) copied to ``out[dest]``: one compiled pass."""
    import numba

    @numba.njit(**PYTHON_ERRORS)
    def kernel(lo, hi, delta, local, dest, out):
        n, M = lo.shape
        acc = np.zeros(M, np.uint16)
        r = 0
        for t in range(n):
            if r == len(local):
                break
            for m in range(M):
                v = np.uint16(lo[t, m]) | np.uint16(np.uint16(hi[t, m]) << np.uint16(8))
                acc[m] = np.uint16(acc[m] + v) if delta else v
            while r < len(local) and local[r] == t:
                out[dest[r], :] = acc
                r += 1

    return kernel


def _quantise(k: np.ndarray, axes: int, prefix: str, version: int) -> dict[str, np.ndarray]:
    """The first ``axes`` channels of ``k [T, J, C]`` on the 1/64 grid: origin, codes and the
    frames stored exactly."""
    T, J = k.shape[:2]
    origin = np.empty((T, axes), np.float32)
    q = np.empty((T, axes, J), np.uint16)
    exact = np.empty(T, np.bool_)
    if T:
        _quantise_kernel()(k, origin, q, exact)
    rows = np.flatnonzero(exact)
    codes = _codes_members(f"{prefix}_q", q, origin) if version == 3 else {f"{prefix}_q": q}
    return {
        f"{prefix}_origin": origin,
        **codes,
        f"{prefix}_exact_rows": rows.astype(np.int64),
        f"{prefix}_exact": np.ascontiguousarray(k[rows, :, :axes].transpose(0, 2, 1)),
    }


@functools.cache
def _quantise_kernel():
    """The encoder as one compiled pass over the frames (numpy needs ~10 passes and a transpose,
    which made writing slower than a plain ``np.savez``); compiled on first use, cached on disk."""
    import numba

    nan_code, steps, max_origin = NAN_CODE, float(STEPS_PER_PX), MAX_ORIGIN_PX

    @numba.njit(**PYTHON_ERRORS)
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
                    d = np.rint(
                        (np.float64(v) - lo[a]) * steps
                    )  # exact in float64: the only error is the rounding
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

    @numba.njit(**PYTHON_ERRORS)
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
    q = _read_codes(z, f"{prefix}_q", rows, origin)  # [T', A, J]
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


def unpack(
    z: NpzMembers, frames: Int[np.ndarray, " n"] | None = None, stride: int | None = None
) -> dict[str, np.ndarray]:
    """The keypoint arrays of a packed file (only the rows of ``frames`` / on ``stride`` when
    given, see :func:`mvbench._npz.rows_of`), plus ``all_frame_index``."""
    version = int(z.read(PACKED_KEY))
    if version not in READS:
        raise ValueError(
            f"packed keypoint form version {version} (this mvbench reads {', '.join(map(str, READS))})"
        )
    fi = z.read("frame_index")
    rows = rows_of(fi, frames, stride)
    xy = _decode(z, "xy", rows, len(fi))
    T, J, _ = xy.shape
    keypoints = np.empty((T, J, 3), np.float32)
    keypoints[..., :2] = xy
    if "confidence_q" in z.names or "confidence_qz" in z.names:
        conf = _read_codes(z, "confidence_q", rows, None).astype(np.float32)
        conf *= np.float32(1.0 / CONF_STEPS)
        keypoints[..., 2] = conf
    else:
        keypoints[..., 2] = z.read("confidence", rows)
    raw = {
        "all_frame_index": fi,
        "frame_index": fi if rows is None else fi[rows],
        "layout": z.read("layout"),
        "keypoints": keypoints,
    }
    if "xyz_q" in z.names or "xyz_qz" in z.names:
        raw["keypoints_3d"] = _decode(z, "xyz", rows, len(fi))
    elif "keypoints_3d" in z.names:
        raw["keypoints_3d"] = z.read("keypoints_3d", rows)
    if "bbox" in z.names:
        raw["bbox"] = z.read("bbox", rows)
    if "person_id" in z.names:
        raw["person_id"] = z.read("person_id", rows)
    if "people" in z.names:  # several people: back to [T, P, J, 3]
        P = int(z.read("people"))
        for name in ("keypoints", "keypoints_3d"):
            if name in raw:
                a = raw[name]
                raw[name] = a.reshape(a.shape[0], P, a.shape[1] // P, a.shape[2])
    return raw
