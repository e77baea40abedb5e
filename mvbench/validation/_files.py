"""A keypoint file judged whole, the same way by ``mvbench validate`` and by every command that
scores it (``evaluate`` reads only the sampled frames, so it asks here for the rest)."""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

import numpy as np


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


def outside_image(keypoints: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``[..., J]`` True where a detection (confidence > 0, finite) lies outside a ``(W, H)`` image
    (pixel centres 0 … W−1, so the image spans −0.5 … W−0.5)."""
    k = np.asarray(keypoints, dtype=np.float64)
    det = (np.nan_to_num(k[..., 2]) > 0) & np.isfinite(k[..., :2]).all(-1)
    x, y = k[..., 0], k[..., 1]
    with np.errstate(invalid="ignore"):
        out = (x < -0.5) | (x > size[0] - 0.5) | (y < -0.5) | (y > size[1] - 0.5)
    return det & out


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
    from mvbench.errors import InputError
    from mvbench.keypoints import read_keypoints

    try:
        kp = read_keypoints(path)
    except InputError as exc:
        return FileCheck(str(exc))
    warnings = []
    if len(kp.frame_index) == 0:
        warnings.append(f"{path}: holds no frames (an empty file counts as a camera without detections)")
    if size is not None:
        out = outside_image(kp.keypoints, size)
        n = int(out.sum())
        if n:
            k = kp.keypoints
            det = int(((np.nan_to_num(k[..., 2]) > 0) & np.isfinite(k[..., :2]).all(-1)).sum())
            xs, ys = k[..., 0][out], k[..., 1][out]
            W, H = size
            warnings.append(f"{path}: {n} of {det} detections lie outside the {W}×{H} image "
                            f"(x {_px(xs.min())}…{_px(xs.max())}, y {_px(ys.min())}…{_px(ys.max())})")
    return FileCheck(None, tuple(warnings))
