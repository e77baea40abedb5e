"""Every person of an imported camera into a keypoint set: the slotting rule the OpenPose and
DeepLabCut readers share (see ``docs/import.md``, "several people").

- A person who holds nothing (no keypoint with confidence > 0) is dropped first.
- A camera whose frames ever hold two or more people is written in the several-people form
  ``[T, P, J, 3]``: ``P`` = the most people in any of its frames, each frame's people in the
  order of the source file, unused slots NaN with confidence 0. ``person_id`` ``[T, P]`` carries
  the source's own ids (−1 where a person has none or a slot is empty); it is written only when
  the source gave at least one id.
- A camera with at most one person per frame stays in the single-person form ``[T, J, 3]``
  (frames with nobody are NaN, confidence 0).

Nobody is chosen here: which person is the subject is decided across cameras, later.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.validation._keypoints import MAX_PEOPLE

Where = str | Path | None  # the file to name in an error


@dataclasses.dataclass
class PeopleStats:
    """What a reader met in one camera: frames, frames with nobody, frames with several people, the
    most people in a frame, confidences clipped to 1, and what it left out (``note``)."""

    frames: int = 0
    empty_frames: int = 0
    multi_person_frames: int = 0
    max_people: int = 0
    clipped_confidences: int = 0
    note: str = ""

    def summary(self) -> str:
        several = (
            f"{self.multi_person_frames} with several people (at most {self.max_people} in a frame)"
            if self.multi_person_frames
            else "one person at most per frame"
        )
        return (
            f"{self.frames} frames, {self.empty_frames} with nobody, {several}"
            + (f", {self.clipped_confidences} confidences > 1 clipped" if self.clipped_confidences else "")
            + (f"; {self.note}" if self.note else "")
        )


def check_people_count(n: int, where: Where, frame: int) -> None:
    """Refuse a frame holding more than ``MAX_PEOPLE`` people (a detector gone wild, or the wrong file)."""
    if n > MAX_PEOPLE:
        raise InputError(
            where,
            f"frame {frame} holds {n} people, more than the {MAX_PEOPLE} a keypoint file "
            f"takes: filter the detections (score, size) before importing",
        )


def slot_people(
    people: Float[np.ndarray, "frames people joints 3"],
    person_id: Int[np.ndarray, "frames people"] | None,
    frame_index: Int[np.ndarray, " frames"],
    layout: str,
    where: Callable[[int], Where],
) -> tuple[KeypointSet, PeopleStats]:
    """Slot every present person of each frame (see the module docstring).

    Args:
        people: ``[T, I, J, 3]`` each frame's candidates in source order, already through the
            missing-value rule (missing keypoints: NaN x/y, confidence 0); candidates holding
            nothing are dropped here.
        person_id: ``[T, I]`` the source's ids (−1 = none), or None when it has none.
        frame_index: ``[T]`` frame numbers.
        layout: the layout name.
        where: the file to name for a problem at row ``t``.

    Raises:
        InputError: a frame with more than ``MAX_PEOPLE`` people, or an id repeated within a frame.
    """
    T, _, J, _ = people.shape
    present = (np.nan_to_num(people[..., 2]) > 0).any(-1)  # [T, I]
    count = present.sum(-1)
    most = int(count.max()) if T else 0
    if most > MAX_PEOPLE:
        t = int(np.argmax(count))
        check_people_count(most, where(t), int(frame_index[t]))
    stats = PeopleStats(
        frames=T,
        empty_frames=int((count == 0).sum()),
        multi_person_frames=int((count > 1).sum()),
        max_people=most,
    )
    rows, cols = np.nonzero(present)
    if most <= 1:
        out = np.full((T, J, 3), np.nan, dtype=np.float32)
        out[..., 2] = 0.0
        out[rows] = people[rows, cols]
        return KeypointSet(out, np.asarray(frame_index, dtype=np.int64), layout), stats
    slot = (np.cumsum(present, axis=-1) - 1)[rows, cols]  # each frame's people packed in source order
    out = np.full((T, most, J, 3), np.nan, dtype=np.float32)
    out[..., 2] = 0.0
    out[rows, slot] = people[rows, cols]
    pid = None
    if person_id is not None and (person_id[rows, cols] >= 0).any():
        pid = np.full((T, most), -1, dtype=np.int64)
        pid[rows, slot] = person_id[rows, cols]
        srt = np.sort(pid, axis=-1)
        dup = ((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0)).any(-1)
        if dup.any():
            t = int(np.argmax(dup))
            ids = srt[t, 1:][(srt[t, 1:] == srt[t, :-1]) & (srt[t, 1:] >= 0)]
            raise InputError(
                where(t),
                f"frame {int(frame_index[t])}: person_id {int(ids[0])} is given to "
                f"two people (ids must be unique within a frame)",
            )
    return KeypointSet(out, np.asarray(frame_index, dtype=np.int64), layout, person_id=pid), stats
