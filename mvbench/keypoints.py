"""Keypoint files (``.npz``, ``docs/formats.md``) and the in-memory :class:`KeypointSet`.

| key            | dtype, shape          | meaning                               |
| -------------- | --------------------- | ------------------------------------- |
| ``keypoints``  | float32 (T, J, 3)     | x px, y px, confidence in [0, 1]      |
| ``frame_index``| int64 (T,)            | frame numbers in the recording        |
| ``layout``     | str                   | a layout name (:mod:`mvbench.layouts`) |
| ``keypoints_3d`` | float32 (T, J, 3), optional | camera-frame 3D, mm             |
| ``bbox``       | float32 (T, 4), optional | x0 y0 x1 y1 px                     |

Several people per frame (a caregiver beside the infant): ``keypoints`` is float32 (T, P, J, 3),
a frame's unused person slots NaN (confidence 0); ``keypoints_3d`` is then (T, P, J, 3) and
``bbox`` (T, P, 4); an optional ``person_id`` int64 (T, P) carries the tool's own person ids
(−1 = none; tracking ids from the writer, not an identity mvbench relies on). Slot order within a
frame carries no meaning. Both forms are valid everywhere; see ``docs/formats.md``.

A missing detection is NaN coordinates or confidence 0; both are legal in ``keypoints``.
Confidence must be within [0, 1] (NaN allowed only together with NaN coordinates).

:func:`read_keypoints` reads files as ``np.savez`` and ``np.savez_compressed`` write them and the
packed form (:mod:`mvbench._packing`, ``write_keypoints(..., packed=True)``); given ``frames`` or
``stride`` it copies only those rows out of uncompressed members (:mod:`mvbench._npz`).
"""

from __future__ import annotations

import dataclasses
import zipfile
import zlib
from pathlib import Path

import numpy as np

from mvbench import _atomic, _packing, validation
from mvbench._npz import NpzMembers, rows_of
from mvbench.errors import InputError


@dataclasses.dataclass
class KeypointSet:
    """One camera's keypoints for one recording.

    Attributes:
        keypoints: ``[T, J, 3]`` x px, y px, confidence (one person), or ``[T, P, J, 3]`` (several
            people per frame, NaN-padded).
        frame_index: ``[T]`` int64, strictly increasing.
        layout: layout name.
        keypoints_3d: optional ``[T, J, 3]`` (``[T, P, J, 3]``) camera-frame mm.
        bbox: optional ``[T, 4]`` (``[T, P, 4]``) px.
        person_id: optional ``[T, P]`` int64 ids the writer gave its people (−1 = none); only
            with the several-people form.
    """

    keypoints: np.ndarray
    frame_index: np.ndarray
    layout: str
    keypoints_3d: np.ndarray | None = None
    bbox: np.ndarray | None = None
    person_id: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.frame_index)

    @property
    def multi(self) -> bool:
        """Whether the set holds the several-people form ``[T, P, J, 3]``."""
        return np.ndim(self.keypoints) == 4

    @property
    def n_people(self) -> int:
        """Person slots per frame (1 for the single-person form)."""
        return int(np.shape(self.keypoints)[1]) if self.multi else 1

    def people(self) -> np.ndarray:
        """``[T, P, J, 3]`` whatever the form (a view; the single-person form gives ``P = 1``)."""
        return self.keypoints if self.multi else self.keypoints[:, None]

    def people_3d(self) -> np.ndarray | None:
        """``[T, P, J, 3]`` camera-frame mm, or ``None``."""
        if self.keypoints_3d is None:
            return None
        return self.keypoints_3d if self.multi else self.keypoints_3d[:, None]

    def people_bbox(self) -> np.ndarray | None:
        """``[T, P, 4]`` px, or ``None``."""
        if self.bbox is None:
            return None
        return self.bbox if self.multi else self.bbox[:, None]

    def select_frames(self, mask_or_idx) -> "KeypointSet":
        """A copy restricted to some frames (boolean mask or indices)."""
        pick = lambda a: None if a is None else a[mask_or_idx]  # noqa: E731
        return KeypointSet(
            self.keypoints[mask_or_idx],
            self.frame_index[mask_or_idx],
            self.layout,
            pick(self.keypoints_3d),
            pick(self.bbox),
            pick(self.person_id),
        )

    def select_people(self, index: np.ndarray) -> "KeypointSet":
        """The single-person set of one chosen slot per frame.

        Args:
            index: ``[T]`` int, the slot of each frame (−1: nobody, NaN keypoints with
                confidence 0 and a NaN box there).
        """
        index = np.asarray(index, dtype=np.int64)
        if index.shape != (len(self),):
            raise ValueError(f"index must be ({len(self)},), got {index.shape}")
        rows, slot = np.arange(len(self)), np.maximum(index, 0)
        none = index < 0

        def take(a, fill_conf):
            if a is None:
                return None
            a = a if self.multi else a[:, None]
            out = np.array(a[rows, slot], dtype=np.float32)
            out[none] = np.nan
            if fill_conf:
                out[none, :, 2] = 0.0
            return out

        return KeypointSet(
            take(self.keypoints, True),
            self.frame_index.copy(),
            self.layout,
            take(self.keypoints_3d, False),
            take(self.bbox, False),
        )


def as_people(kp: KeypointSet) -> KeypointSet:
    """``kp`` in the several-people form (``P = 1`` for a single-person set; the same set if it is
    one already)."""
    if kp.multi:
        return kp
    return KeypointSet(
        kp.keypoints[:, None],
        kp.frame_index,
        kp.layout,
        None if kp.keypoints_3d is None else kp.keypoints_3d[:, None],
        None if kp.bbox is None else kp.bbox[:, None],
    )


def stack_people(
    frames: list[np.ndarray],
    n_joints: int,
    max_people: int | None = None,
) -> np.ndarray:
    """Per-frame person arrays ``[P_t, J, 3]`` (any ``P_t ≥ 0``) → ``[T, P, J, 3]`` float32, NaN-padded
    with confidence 0 (``P`` = the largest ``P_t``, at least 1; or ``max_people``)."""
    P = max([len(f) for f in frames] + [1]) if max_people is None else int(max_people)
    out = np.full((len(frames), P, n_joints, 3), np.nan, dtype=np.float32)
    out[..., 2] = 0.0
    for t, f in enumerate(frames):
        if len(f):
            out[t, : len(f)] = f
    return out


def validate(kp: KeypointSet, path: str | Path | None = None) -> None:
    """Raise :class:`InputError` naming ``path`` on the first problem found (the checks live in
    :func:`mvbench.validation.check_keypoint_set`)."""
    validation.check_keypoint_set(kp, path)


def check_frame_index(fi: np.ndarray, path: str | Path | None = None) -> None:
    """Raise :class:`InputError` unless ``fi`` is strictly increasing."""
    fi = np.asarray(fi)
    if fi.ndim == 1 and fi.size > 1 and np.any(np.diff(fi) <= 0):
        bad = int(np.argmax(np.diff(fi) <= 0))
        raise InputError(
            path, f"frame_index not strictly increasing at position {bad + 1} ({fi[bad]} → {fi[bad + 1]})"
        )


def read_keypoints(
    path: str | Path, check: bool = True, frames: np.ndarray | None = None, stride: int | None = None
) -> KeypointSet:
    """Load a keypoint ``.npz``; raises :class:`InputError` naming the file when it is unreadable
    or invalid.

    Args:
        path: a keypoint file as ``np.savez`` / ``np.savez_compressed`` write it, or the packed
            form of :func:`write_keypoints` (``packed=True``).
        check: validate what was read.
        frames: read only the frames whose ``frame_index`` is in ``frames`` (e.g. the sampled
            ones); the others are never decoded where the file's members are stored uncompressed
            (``np.savez``, the packed form): those are memory-mapped and only these rows copied.
        stride: read only the frames with ``frame_index % stride == 0`` (with ``frames``: both).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "keypoint file not found")
    try:
        raw = _read_arrays(path, frames, stride)
        if check:  # dtypes before any cast (an int16 file would otherwise be silently truncated)
            validation.check_keypoint_arrays(raw, path)
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError, IndexError, zlib.error) as exc:
        raise InputError(path, f"unreadable keypoint file ({type(exc).__name__}: {exc})") from None
    kp = KeypointSet(
        keypoints=np.asarray(raw["keypoints"], dtype=np.float32),
        frame_index=np.asarray(raw["frame_index"]).astype(np.int64),
        layout=str(raw["layout"]),
        keypoints_3d=np.asarray(raw["keypoints_3d"], dtype=np.float32) if "keypoints_3d" in raw else None,
        bbox=np.asarray(raw["bbox"], dtype=np.float32) if "bbox" in raw else None,
        person_id=np.asarray(raw["person_id"]).astype(np.int64) if "person_id" in raw else None,
    )
    if check:
        if frames is not None or stride is not None:  # rows read are checked; the frame numbers of all
            check_frame_index(raw["all_frame_index"], path)
        validate(kp, path)
    return kp


def _read_arrays(path: Path, frames, stride) -> dict:
    """The keypoint file's arrays (the selected rows only, if any) plus ``all_frame_index``."""
    with NpzMembers(path) as z:
        if _packing.PACKED_KEY in z.names:
            return _packing.unpack(z, frames, stride)
        missing = {"keypoints", "frame_index", "layout"} - z.names
        if missing:
            raise InputError(path, f"missing key(s) {', '.join(sorted(missing))}")
        fi = z.read("frame_index")
        members = {
            name: z.array(name)
            for name in ("keypoints", "keypoints_3d", "bbox", "person_id")
            if name in z.names
        }
        if (
            frames is not None or stride is not None
        ):  # the whole file's frame numbers and rows, as a full read checks them
            validation.check_keypoint_arrays({"frame_index": fi}, path)
            validation.check_row_counts(
                {"frame_index": fi.shape, **{n: a.shape for n, a in members.items()}}, path
            )
        rows = rows_of(fi, frames, stride)
        raw = {
            "all_frame_index": fi,
            "frame_index": fi if rows is None else fi[rows],
            "layout": z.read("layout"),
        }
        for name, a in members.items():
            raw[name] = np.array(a) if rows is None else np.asarray(a[rows])
        return raw


def write_keypoints(
    path: str | Path, kp: KeypointSet, check: bool = True, compressed: bool = True, packed: bool | int = False
) -> None:
    """Write a :class:`KeypointSet` atomically.

    Args:
        compressed: ``np.savez_compressed`` (smallest for plain files, slowest to write and read:
            every read decodes all frames); ``False`` writes plain ``np.savez``.
        packed: the packed form (:mod:`mvbench._packing`: 2D and 3D coordinates on a 1/64 px /
            1/64 mm grid, at most 0.0078 off; confidences in [0, 1] at most 7.7e-6 off; boxes
            exact). ``True`` or ``3``: the codes entropy-coded in chunks of 50 frames (~5
            bytes per noisy 2D keypoint instead of 12; a read decodes the chunks holding the
            frames asked for); ``2``: the codes as plain members (6 bytes per keypoint, the rows
            memory-mapped). Overrides ``compressed``.
    """
    if check:
        validate(kp, path)
    keypoints = np.asarray(kp.keypoints, dtype=np.float32)
    version = _packing.VERSION if packed is True else int(packed)
    arrays = _packing.pack(keypoints, kp.keypoints_3d, version) if packed else dict(keypoints=keypoints)
    arrays.update(frame_index=np.asarray(kp.frame_index, dtype=np.int64), layout=np.array(kp.layout))
    if kp.keypoints_3d is not None and not packed:
        arrays["keypoints_3d"] = np.asarray(kp.keypoints_3d, dtype=np.float32)
    if kp.bbox is not None:
        arrays["bbox"] = np.asarray(kp.bbox, dtype=np.float32)
    if kp.person_id is not None:
        arrays["person_id"] = np.asarray(kp.person_id, dtype=np.int64)
    deflate = _packing.DEFLATED if packed and version == 3 else ()
    _atomic.save_npz(path, compressed=compressed and not packed, deflate=deflate, **arrays)
