"""A keypoint file judged whole, the same way by ``mvbench validate`` and by every command that
scores it (``evaluate`` reads only the sampled frames, so it asks here for the rest)."""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

import numpy as np

from mvbench import _packing
from mvbench._npz import NpzMembers
from mvbench.errors import InputError
from mvbench.keypoints import read_keypoints
from mvbench.validation import outside_image


@dataclasses.dataclass(frozen=True)
class FileCheck:
    """What :func:`check_keypoint_file` found.

    Attributes:
        error: the refusal (``path: problem``, what a full read raises), or None when usable.
        warnings: ``path: problem`` lines for a usable file whose numbers may be off: detections
            outside the image, no frames at all.
    """

    error: str | None
    warnings: tuple[str, ...] = ()


def _px(v: float) -> str:
    return f"{v:.0f}" if abs(v) < 1e7 else f"{v:.3g}"


def check_keypoint_file(path: str | os.PathLike, image_size: tuple[int, int] | None = None) -> FileCheck:
    """Read the whole keypoint file at ``path`` with every check (:func:`mvbench.keypoints.read_keypoints`)
    and look at its detections against a ``(W, H)`` image (None: not looked at). Memoised per
    process while the file is unchanged (size, mtime, inode, ctime)."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        stamp = None
    else:
        stamp = (st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns)
    size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
    return _check(str(path), stamp, size)


@functools.lru_cache(maxsize=256)
def _check(path: str, stamp: tuple | None, size: tuple[int, int] | None) -> FileCheck:
    clean = _screen(Path(path), size)
    if clean is not None:
        return clean
    try:
        kp = read_keypoints(path)
    except InputError as exc:
        return FileCheck(str(exc))
    return FileCheck(None, _warnings(path, kp.keypoints, size))


def _warnings(path, keypoints: np.ndarray, size: tuple[int, int] | None) -> tuple[str, ...]:
    """A usable file's warnings: no frames; detections outside the image."""
    out = []
    k = np.asarray(keypoints)
    if k.shape[0] == 0:
        out.append(f"{path}: holds no frames (an empty file counts as a camera without detections)")
    if size is None or not k.size:
        return tuple(out)
    W, H = size
    x, y = k[..., 0], k[..., 1]
    # every coordinate inside (NaN ignored) settles it without the per-detection pass
    if (
        np.fmin.reduce(x, axis=None) >= -0.5
        and np.fmax.reduce(x, axis=None) <= W - 0.5
        and np.fmin.reduce(y, axis=None) >= -0.5
        and np.fmax.reduce(y, axis=None) <= H - 0.5
    ):
        return tuple(out)
    outside = outside_image(k, size)
    n = int(outside.sum())
    if n:
        det = int(((np.nan_to_num(k[..., 2]) > 0) & np.isfinite(k[..., :2]).all(-1)).sum())
        xs, ys = x[outside], y[outside]
        out.append(
            f"{path}: {n} of {det} detections lie outside the {W}×{H} image "
            f"(x {_px(xs.min())}…{_px(xs.max())}, y {_px(ys.min())}…{_px(ys.max())})"
        )
    return tuple(out)


def _screen(path: Path, size: tuple[int, int] | None) -> FileCheck | None:
    """The verdict of a full read for a file that is clean, reached without its copy and its checks'
    temporaries (evaluate judges every file it scores): a read of no frame checks the header, the
    dtypes, the layout and the whole file's frame numbers and row counts; one pass per value rule of
    :func:`mvbench.validation.check_keypoint_set` looks at every row. Anything found, or a file not
    in the plain single-person form, returns None: the full read then gives the verdict (and its
    words), so this never decides a refusal."""
    try:
        read_keypoints(path, frames=np.zeros(0, dtype=np.int64))
        with NpzMembers(path) as z:
            if _packing.PACKED_KEY in z.names:
                return None
            k = z.array("keypoints")
            if k.ndim != 3 or k.dtype.kind != "f" or (k.shape[0] and z.read("frame_index").min() < 0):
                return None
            x, y, c = k[..., 0], k[..., 1], k[..., 2]
            if np.isinf(k).any() or (np.isnan(c) & ~(np.isnan(x) | np.isnan(y))).any():
                return None
            if c.size and (np.fmin.reduce(c, axis=None) < 0 or np.fmax.reduce(c, axis=None) > 1):
                return None
            for name in ("keypoints_3d", "bbox"):
                if name in z.names and np.isinf(z.array(name)).any():
                    return None
            return FileCheck(None, _warnings(path, k, size))
    except (InputError, OSError, ValueError, KeyError):
        return None
