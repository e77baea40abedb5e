"""Frame sources for board detection: a video file, a folder of images or a glob.

Frames are addressed by index (video frame number, or position in the sorted file list), so
cameras filmed in sync share indices. Reading returns grey uint8 images, turned as they are shown:
a video's rotation metadata (phones filming in portrait, cameras mounted upside down) and a photo's
EXIF orientation are applied, as every OpenCV-based tool reads them, so the calibration is of the
image the 2D keypoints are found in.
"""

from __future__ import annotations

import glob as _glob
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np

from mvbench.errors import InputError
from mvbench.video import probe, read_video

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}


class FrameSource:
    """Grey frames from a video, an image folder or a glob pattern.

    Args:
        path: a video file, a directory of images (sorted by name) or a glob (``"cam1/*.png"``).

    Raises:
        InputError: the path does not exist, matches no images, or the video can't be read.
    """

    def __init__(self, path: str | Path):
        self.path = str(path)
        p = Path(path)
        self.files: list[Path] | None = None
        self.rotation_deg = 0  # the rotation a video's metadata asks for (applied to every frame read)
        if any(ch in self.path for ch in "*?["):
            self.files = sorted(
                Path(f) for f in _glob.glob(self.path) if Path(f).suffix.lower() in IMAGE_SUFFIXES
            )
            if not self.files:
                raise InputError(path, "glob matches no images")
        elif p.is_dir():
            self.files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not self.files:
                raise InputError(path, "folder holds no images")
        elif not p.exists():
            raise InputError(path, "not found")
        if self.files is not None:
            first = cv2.imread(str(self.files[0]), cv2.IMREAD_GRAYSCALE)
            if first is None:
                raise InputError(self.files[0], "unreadable image")
            self.n_frames = len(self.files)
            self.size = (first.shape[1], first.shape[0])
        else:
            info = probe(self.path)
            first = next(read_video(self.path, np.zeros(1, np.int64)), None) if info is not None else None
            if first is None:
                raise InputError(path, "unreadable video (no frame could be decoded)")
            self.rotation_deg = info.rotation_deg
            self.n_frames = info.frames if info.frames > 0 else 1
            self.size = (first[1].shape[1], first[1].shape[0])

    def read(self, indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, grey [H, W] uint8)`` for the sorted ``indices`` (unreadable ones skipped).

        Videos are read from a seek to the first index on, sequentially after it (frames between
        indices are grabbed, not converted to images).
        """
        idx = sorted(set(int(i) for i in indices))
        if not idx:
            return
        if self.files is not None:
            for i in idx:
                if 0 <= i < len(self.files):
                    img = cv2.imread(str(self.files[i]), cv2.IMREAD_GRAYSCALE)
                    if img is not None:
                        yield i, img
            return
        for i, frame in read_video(self.path, np.asarray(idx, np.int64), seek=True):
            yield i, (cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame)


def sample_indices(n_frames: int, max_frames: int | None) -> np.ndarray:
    """``max_frames`` indices spread evenly over ``[0, n_frames)`` (all when None or enough)."""
    if max_frames is None or max_frames >= n_frames:
        return np.arange(n_frames)
    return np.unique(np.linspace(0, n_frames - 1, max(1, max_frames)).round().astype(np.int64))
