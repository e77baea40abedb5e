"""The subject among a model's people: per camera and frame, which of the model's detections is
scored, and how often the model's own choice would have been another person.

A model whose files hold several people (the several-people form) is scored on the person that
matches the subject's reference (:func:`mvbench.people.match_subject`); the reference source itself
on the slots its association chose. Every model, single-person ones too, gets the identity counts
(``identity_*`` in ``extra``): camera-frames with the subject in view, those where no detection of
the model matched it (the subject missed), and those where the model's best-scoring person was
not the subject (identity errors: another person scored higher, or the model found only another
person).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mvbench.keypoints import KeypointSet
from mvbench.layouts import mapping
from mvbench.people import MatchCounts, best_scoring, match_joints, match_subject, on_frames

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.evaluate.reference import Reference

IDENTITY_KEYS = (
    "identity_in_view",
    "identity_detected",
    "identity_missed",
    "identity_errors",
    "identity_several",
)


def subject_projection(rig: Rig, ref: Reference, camera: int, layout: str) -> np.ndarray:
    """``[T, Jm, 2]`` the subject's reference projected into ``camera``, in ``layout``'s joints (NaN
    where the reference lacks the joint or a point)."""
    from mvbench.layouts import get_layout

    src, dst = mapping(layout, ref.layout)
    out = np.full((len(ref.frame_index), len(get_layout(layout)), 2), np.nan)
    if src.size:
        pts = np.asarray(ref.points[:, dst], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            cam = rig.cameras[camera]
            in_front = cam.world_to_camera(pts)[..., 2] > 1.0
            px = cam.project(pts)
        out[:, src] = np.where(in_front[..., None], px, np.nan)
    return out


def subject_of_model(
    rig: Rig,
    ref: Reference,
    sets: list[KeypointSet | None],
    reference_slots: bool,
) -> tuple[list[KeypointSet | None], dict]:
    """The sets to score (single-person, on the reference's frames where a camera held several
    people) and the identity counts.

    Args:
        rig, ref: the session's rig and the recording's :class:`~mvbench.evaluate.reference.Reference`.
        sets: the model's per-camera sets (either form; ``None``: no output).
        reference_slots: the model is the reference source itself: its several-people files are
            reduced by the reference's own ``subject_slot``.

    Returns:
        ``(sets, counts)`` with ``counts`` the :data:`IDENTITY_KEYS` summed over cameras
        (``identity_several``: the cameras whose files held several people, plus one when the
        reference did).
    """
    frames = ref.frame_index
    total = MatchCounts()
    several = int(ref.subject_slot is not None)
    out = []
    for c, kp in enumerate(sets):
        if kp is None:
            out.append(None)
            continue
        placed = on_frames(kp, frames)
        people = placed.people()
        slot, in_view = match_subject(
            people,
            subject_projection(rig, ref, c, kp.layout),
            tuple(rig.cameras[c].size),
            joints=match_joints(kp.layout),
        )
        if reference_slots and ref.subject_slot is not None:
            slot = np.asarray(ref.subject_slot[c], dtype=np.int64)
        total = total.add(MatchCounts.of(slot, best_scoring(people), in_view))
        out.append(placed.select_people(slot) if kp.multi else kp)
        several += int(kp.multi and kp.n_people > 1)
    return out, {
        "identity_in_view": total.in_view,
        "identity_detected": total.detected,
        "identity_missed": total.missed,
        "identity_errors": total.identity_errors,
        "identity_several": several,
    }
