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
from pathlib import Path

import numpy as np

from mvbench import _atomic
from mvbench.errors import InputError
from mvbench.layouts import LAYOUTS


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
    """Raise :class:`InputError` naming ``path`` on the first problem found."""
    if kp.layout not in LAYOUTS:
        raise InputError(path, f"unknown layout {kp.layout!r} (known: {', '.join(sorted(LAYOUTS))})")
    J = len(LAYOUTS[kp.layout])
    k = kp.keypoints
    if k.ndim != 3 or k.shape[2] != 3:
        raise InputError(path, f"'keypoints' must be (T, J, 3), got {k.shape}")
    if k.shape[1] != J:
        raise InputError(path, f"layout {kp.layout} has {J} keypoints but 'keypoints' has {k.shape[1]}")
    fi = kp.frame_index
    if fi.ndim != 1 or fi.shape[0] != k.shape[0]:
        raise InputError(path, f"'frame_index' must be ({k.shape[0]},), got {fi.shape}")
    if fi.size > 1 and np.any(np.diff(fi) <= 0):
        bad = int(np.argmax(np.diff(fi) <= 0))
        raise InputError(path, f"frame_index not strictly increasing at position {bad + 1} ({fi[bad]} → {fi[bad + 1]})")
    conf = k[..., 2]
    xy_nan = np.isnan(k[..., 0]) | np.isnan(k[..., 1])
    if np.any(np.isnan(conf) & ~xy_nan):
        raise InputError(path, "NaN confidence on a detection with finite coordinates")
    c = conf[~np.isnan(conf)]
    if c.size and (c.min() < 0 or c.max() > 1):
        raise InputError(path, f"confidence outside [0, 1] (range {c.min():.3g}…{c.max():.3g})")
    if np.any(np.isinf(k)):
        raise InputError(path, "infinite values in 'keypoints'")
    for name in ("keypoints_3d", "bbox"):
        a = getattr(kp, name)
        if a is not None and a.shape[0] != k.shape[0]:
            raise InputError(path, f"'{name}' has {a.shape[0]} frames but 'keypoints' has {k.shape[0]}")
    if kp.keypoints_3d is not None and kp.keypoints_3d.shape[1:] != (J, 3):
        raise InputError(path, f"'keypoints_3d' must be (T, {J}, 3), got {kp.keypoints_3d.shape}")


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
            kp = KeypointSet(
                keypoints=np.asarray(z["keypoints"], dtype=np.float32),
                frame_index=np.asarray(z["frame_index"]).astype(np.int64),
                layout=str(z["layout"]),
                keypoints_3d=np.asarray(z["keypoints_3d"], dtype=np.float32) if "keypoints_3d" in keys else None,
                bbox=np.asarray(z["bbox"], dtype=np.float32) if "bbox" in keys else None,
            )
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise InputError(path, f"unreadable keypoint file ({type(exc).__name__}: {exc})") from None
    if check:
        validate(kp, path)
    return kp


def write_keypoints(path: str | Path, kp: KeypointSet, check: bool = True, compressed: bool = True) -> None:
    """Write a :class:`KeypointSet` atomically (``compressed=False`` trades disk for speed)."""
    if check:
        validate(kp, path)
    arrays = dict(
        keypoints=np.asarray(kp.keypoints, dtype=np.float32),
        frame_index=np.asarray(kp.frame_index, dtype=np.int64),
        layout=np.array(kp.layout),
    )
    if kp.keypoints_3d is not None:
        arrays["keypoints_3d"] = np.asarray(kp.keypoints_3d, dtype=np.float32)
    if kp.bbox is not None:
        arrays["bbox"] = np.asarray(kp.bbox, dtype=np.float32)
    _atomic.save_npz(path, compressed=compressed, **arrays)
