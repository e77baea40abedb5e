"""Pseudo-labels read from a directory (what a lab gets by running Sapiens 2 and a detector offline).

Schema — one ``.npz`` per recording, camera and frame::

    DIR/<subject>/<session>/<recording>/<camera>/<frame_index:06d>.npz

| key            | dtype, shape         | meaning                                                   |
| -------------- | -------------------- | --------------------------------------------------------- |
| ``keypoints``  | float32 (308, 3)     | Goliath-308 x, y (crop px), confidence                    |
| ``depth``      | float32 (H, W)       | relative depth (any affine map of z); NaN = invalid        |
| ``normals``    | float32 (H, W, 3)    | unit normals, teacher convention; 0 off the body          |
| ``segmentation`` | int32 (H, W)       | body-part classes, 0 = background (teacher's class ids)   |
| ``mask``       | bool (H, W)          | the infant mask from the detector                         |
| ``det_score``  | float32 ()           | the detector's score for the infant                       |
| ``bbox``       | float32 (4,)         | x0, y0, x1, y1 full-image px: the detector box the crop was cut from (padding 1.25, aspect W/H 0.75) |
| ``mask_area_px`` | float32 ()         | mask area in full-image px                                |
| ``touches_edge`` | bool (), optional  | the detection runs off the frame                          |

The crop is the lab's: crop jitter cannot change cached labels (``fixed_crop``). Every label of a
directory must have the run's crop size. :func:`write_label` writes one file atomically;
:func:`dump_teacher` labels frames with any teacher (e.g. the synthetic one) into this schema.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np
from jaxtyping import Float

from distill.teachers.base import LABEL_KEYS, TeacherLabel
from mvbench import io
from mvbench.errors import InputError

if TYPE_CHECKING:
    from distill.teachers.base import Teacher
    from mvbench.cohort import Recording


def label_path(root: str | os.PathLike, recording: Recording, camera: str, frame_index: int) -> Path:
    s = recording.session
    return Path(root) / s.subject / s.name / recording.name / camera / f"{int(frame_index):06d}.npz"


def write_label(
    root: str | os.PathLike, recording: Recording, camera: str, frame_index: int, label: TeacherLabel
) -> Path:
    """Write one label file (atomically)."""
    path = label_path(root, recording, camera, frame_index)
    io.save_npz(path, **label.arrays())
    return path


def read_label(path: str | os.PathLike) -> TeacherLabel:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in LABEL_KEYS if k not in z.files]
            if missing:
                raise InputError(path, f"label file lacks key(s) {', '.join(missing)}")
            label = TeacherLabel.from_arrays({k: z[k] for k in z.files})
    except InputError:
        raise
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(path, f"unreadable label file ({type(exc).__name__}: {exc})") from None
    H, W = label.depth.shape
    if (
        label.keypoints.shape != (308, 3)
        or label.normals.shape != (H, W, 3)
        or label.mask.shape != (H, W)
        or label.segmentation.shape != (H, W)
    ):
        raise InputError(
            path,
            "label arrays have inconsistent shapes (keypoints (308,3); depth, normals, "
            "segmentation, mask (H,W[,3]))",
        )
    return label


class CachedTeacher:
    """Labels from ``DIR`` (schema above); a frame without a file gives ``None``."""

    fixed_crop = True

    def __init__(self, root):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(self.root, "teacher label directory not found")
        if (
            next(self.root.glob("*/*/*/*/*.npz"), None) is None
        ):  # else every frame is rejected, as if by [gate]
            raise InputError(
                self.root,
                "teacher label directory holds no label file "
                "(<subject>/<session>/<recording>/<camera>/<frame>.npz): write them with "
                "`mvbench distill teach COHORT ... --out DIR` first",
            )
        self.name = f"cached:{self.root}"

    def label(
        self,
        recording: Recording,
        camera: str,
        frame_index: int,
        bbox: Float[np.ndarray, "4"] | None = None,
        crop_hw: tuple[int, int] | None = None,
    ) -> TeacherLabel | None:
        path = label_path(self.root, recording, camera, frame_index)
        if not path.is_file():
            return None
        label = read_label(path)
        if crop_hw is not None and label.depth.shape != tuple(crop_hw):
            raise InputError(
                path, f"label crop is {label.depth.shape} but the run's crop_hw is {tuple(crop_hw)}"
            )
        return label


def dump_teacher(
    teacher: Teacher,
    root: str | os.PathLike,
    items: Iterable[tuple[Recording, str, int]],
    crop_hw: tuple[int, int],
    bbox_of: Callable[[Recording, str, int], Float[np.ndarray, "4"]],
) -> int:
    """Label ``items`` with ``teacher`` and write them in the cached schema.

    Args:
        teacher: any teacher; root: output directory.
        items: iterable of ``(recording, camera, frame_index)``.
        crop_hw: crop size; bbox_of: ``(recording, camera, frame_index) -> [4]`` detector bbox.

    Returns:
        number of label files written (frames the teacher has nothing for are skipped).
    """
    n = 0
    for rec, cam, f in items:
        label = teacher.label(rec, cam, int(f), bbox_of(rec, cam, int(f)), tuple(crop_hw))
        if label is not None:
            write_label(root, rec, cam, int(f), label)
            n += 1
    return n
