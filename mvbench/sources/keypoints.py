"""``keypoints:SOURCE``: a model's outputs already stored in the cohort as keypoint files."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Int

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.sources.registry import register_source
from mvbench.sources.spec import Spec

if TYPE_CHECKING:
    from mvbench.cohort import Cohort, Recording


class KeypointsSource:
    """Reads ``<recording>/keypoints/<source>/<camera>.npz`` (``docs/formats.md``).

    Args:
        source: the folder name under ``keypoints/`` (e.g. ``sapiens``, ``sam3d-sim``).
    """

    def __init__(self, source: str):
        from mvbench.validation import check_name

        self.source = check_name("keypoint source", source, None)
        self.name = source

    def __repr__(self) -> str:
        return f"KeypointsSource({self.source!r})"

    def check_present(self, cohort: Cohort, recordings: list[Recording]) -> None:
        """:class:`~mvbench.errors.InputError` when no recording of ``cohort`` has this source (a
        typo would otherwise give a column of dashes), as ``--reference``'s check says it."""
        from mvbench.validation import check_source_present

        check_source_present(cohort, self.source, f"--model keypoints:{self.source}:")

    def searched(self, recording: Recording) -> str:
        """The folder looked in for ``recording``'s files."""
        return str(recording.path / "keypoints" / self.source)

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]
    ) -> KeypointSet | None:
        """The file's frames that are in ``frame_index``; ``None`` when the camera's file is absent.

        Raises:
            InputError: the file exists but is unreadable or invalid.
        """
        path = recording.keypoint_path(self.source, camera)
        if not path.exists():
            return None
        return recording.load(self.source, camera, frames=np.asarray(frame_index))

    def fingerprint(self, recording: Recording) -> str:
        """Content digests of this source's files for ``recording`` (:func:`mvbench._digest.file_digest`)."""
        from mvbench import _digest
        from mvbench._digest import file_digest

        d = recording.path / "keypoints" / self.source
        files = sorted(d.glob("*.npz")) if d.is_dir() else []
        return _digest.key(self.source, "|", *(f"{p.name}:{file_digest(p)};" for p in files))


@register_source("keypoints", form="keypoints:SOURCE")
def keypoints_source(spec: Spec) -> KeypointsSource:
    """``keypoints:SOURCE`` → :class:`KeypointsSource` (no options)."""
    if spec.options:
        raise InputError(None, f"model spec {spec.text!r}: keypoints:SOURCE takes no options")
    return KeypointsSource(spec.target)
