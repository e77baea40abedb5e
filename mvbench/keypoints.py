"""Keypoint files (``.npz``, DESIGN §4) and the in-memory :class:`KeypointSet`.

| key            | dtype, shape          | meaning                               |
| -------------- | --------------------- | ------------------------------------- |
| ``keypoints``  | float32 (T, J, 3)     | x px, y px, confidence in [0, 1]      |
| ``frame_index``| int64 (T,)            | frame numbers in the recording        |
| ``layout``     | str                   | a layout name (:mod:`mvbench.layouts`) |
| ``keypoints_3d`` | float32 (T, J, 3), optional | camera-frame 3D, mm             |
| ``bbox``       | float32 (T, 4), optional | x0 y0 x1 y1 px                     |

A missing detection is NaN coordinates or confidence 0; both are legal in ``keypoints``.
Confidence must be within [0, 1] (NaN allowed only together with NaN coordinates).
"""

from __future__ import annotations

import dataclasses
import zipfile
import zlib
from pathlib import Path

import numpy as np

from mvbench import _atomic, validation
from mvbench.errors import InputError


@dataclasses.dataclass
class KeypointSet:
    """One camera's keypoints for one recording.

    Attributes:
        keypoints: ``[T, J, 3]`` x px, y px, confidence.
        frame_index: ``[T]`` int64, strictly increasing.
        layout: layout name.
        keypoints_3d: optional ``[T, J, 3]`` camera-frame mm.
        bbox: optional ``[T, 4]`` px.
    """

    keypoints: np.ndarray
    frame_index: np.ndarray
    layout: str
    keypoints_3d: np.ndarray | None = None
    bbox: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.frame_index)

    def select_frames(self, mask_or_idx) -> "KeypointSet":
        """A copy restricted to some frames (boolean mask or indices)."""
        pick = lambda a: None if a is None else a[mask_or_idx]  # noqa: E731
        return KeypointSet(self.keypoints[mask_or_idx], self.frame_index[mask_or_idx], self.layout,
                           pick(self.keypoints_3d), pick(self.bbox))


def validate(kp: KeypointSet, path: str | Path | None = None) -> None:
    """Raise :class:`InputError` naming ``path`` on the first problem found (the checks live in
    :func:`mvbench.validation.check_keypoint_set`)."""
    validation.check_keypoint_set(kp, path)


def read_keypoints(path: str | Path, check: bool = True) -> KeypointSet:
    """Load a keypoint ``.npz``; raises :class:`InputError` naming the file when it is unreadable
    or invalid."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "keypoint file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            missing = {"keypoints", "frame_index", "layout"} - keys
            if missing:
                raise InputError(path, f"missing key(s) {', '.join(sorted(missing))}")
            raw = {k: z[k] for k in ("keypoints", "frame_index", "layout", "keypoints_3d", "bbox") if k in keys}
        if check:  # dtypes before any cast (an int16 file would otherwise be silently truncated)
            validation.check_keypoint_arrays(raw, path)
        kp = KeypointSet(
            keypoints=np.asarray(raw["keypoints"], dtype=np.float32),
            frame_index=np.asarray(raw["frame_index"]).astype(np.int64),
            layout=str(raw["layout"]),
            keypoints_3d=np.asarray(raw["keypoints_3d"], dtype=np.float32) if "keypoints_3d" in raw else None,
            bbox=np.asarray(raw["bbox"], dtype=np.float32) if "bbox" in raw else None,
        )
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError, zlib.error) as exc:
        raise InputError(path, f"unreadable keypoint file ({type(exc).__name__}: {exc})") from None
    if check:
        validate(kp, path)
    return kp


def write_keypoints(path: str | Path, kp: KeypointSet, check: bool = True, compressed: bool = True) -> None:
    """Write a :class:`KeypointSet` atomically (``compressed=False`` trades disk for speed)."""
    arrays = dict(
        keypoints=np.asarray(kp.keypoints, dtype=np.float32),
        frame_index=np.asarray(kp.frame_index, dtype=np.int64),
        layout=np.array(kp.layout),
    )
    if kp.keypoints_3d is not None:
        arrays["keypoints_3d"] = np.asarray(kp.keypoints_3d, dtype=np.float32)
    if kp.bbox is not None:
        arrays["bbox"] = np.asarray(kp.bbox, dtype=np.float32)
    if check:  # what is written, as the reader will see it
        validate(KeypointSet(arrays["keypoints"], arrays["frame_index"], kp.layout, arrays.get("keypoints_3d"),
                             arrays.get("bbox")), path)
    _atomic.save_npz(path, compressed=compressed, **arrays)
