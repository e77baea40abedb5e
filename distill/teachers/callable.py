"""A teacher from a user factory that labels frames live: ``module:pkg.mod:factory`` →
``factory()`` returns an object with ``label(recording, camera, frame_index, bbox, crop_hw)`` giving a
:class:`~distill.teachers.base.TeacherLabel` (or a dict with its keys), or such a function."""

from __future__ import annotations

from typing import TYPE_CHECKING

from distill.teachers.base import LABEL_KEYS, TeacherLabel
from mvbench.errors import InputError

if TYPE_CHECKING:
    import numpy as np
    from jaxtyping import Float
    from mvbench.cohort import Recording


class CallableTeacher:
    """Wrap a user labeller; dicts are converted and checked for the label keys."""

    def __init__(self, fn, name: str = "callable", fixed_crop: bool = False):
        self._fn = getattr(fn, "label", fn)
        if not callable(self._fn):
            raise InputError(None, f"teacher factory gave {type(fn).__name__}, not a labeller")
        self.name = name
        self.fixed_crop = bool(getattr(fn, "fixed_crop", fixed_crop))

    def label(
        self,
        recording: Recording,
        camera: str,
        frame_index: int,
        bbox: Float[np.ndarray, "4"],
        crop_hw: tuple[int, int],
    ) -> TeacherLabel | None:
        out = self._fn(recording, camera, frame_index, bbox, crop_hw)
        if out is None or isinstance(out, TeacherLabel):
            return out
        if isinstance(out, dict):
            missing = [k for k in LABEL_KEYS if k not in out]
            if missing:
                raise InputError(None, f"teacher {self.name} returned a label without {', '.join(missing)}")
            return TeacherLabel.from_arrays(out)
        raise InputError(None, f"teacher {self.name} returned {type(out).__name__}, not a TeacherLabel")


def load_callable(spec: str) -> CallableTeacher:
    from mvbench.sources.module import load_module_source

    return CallableTeacher(load_module_source(spec), name=spec)
