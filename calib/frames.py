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
            self.files = sorted(Path(f) for f in _glob.glob(self.path) if Path(f).suffix.lower() in IMAGE_SUFFIXES)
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
            cap = _open_video(self.path)
            ok, frame = cap.read() if cap.isOpened() else (False, None)
            self.rotation_deg = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META) or 0)) % 360
            if not ok:
                cap.release()
                raise InputError(path, "unreadable video (no frame could be decoded)")
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            cap.release()
            self.n_frames = n if n > 0 else 1
            self.size = (frame.shape[1], frame.shape[0])

    def read(self, indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, grey [H, W] uint8)`` for the sorted ``indices`` (unreadable ones skipped).

        Videos are decoded sequentially from the first index (``grab`` skips frames without
        decoding them to images), which is faster and more reliable than seeking.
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
        cap = _open_video(self.path)
        try:
            if idx[0] > 0:
                cap.set(cv2.CAP_PROP_POS_FRAMES, idx[0])
            pos = idx[0]
            for i in idx:
                while pos < i:
                    if not cap.grab():
                        return
                    pos += 1
                ok, frame = cap.read()
                pos += 1
                if not ok:
                    return
                yield i, (cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame)
        finally:
            cap.release()


def _open_video(path: str) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(path)
    cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1)  # frames as shown (OpenCV's default, said once here)
    return cap


def sample_indices(n_frames: int, max_frames: int | None) -> np.ndarray:
    """``max_frames`` indices spread evenly over ``[0, n_frames)`` (all when None or enough)."""
    if max_frames is None or max_frames >= n_frames:
        return np.arange(n_frames)
    return np.unique(np.linspace(0, n_frames - 1, max(1, max_frames)).round().astype(np.int64))
