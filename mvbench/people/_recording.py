"""One recording's per-camera keypoint sets with several people → the subject's single-person sets."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Float, Int

from mvbench.keypoints import KeypointSet
from mvbench.people._identify import AssociationParams, Identity, SubjectRule, identify


def needs_association(sets: Sequence[KeypointSet | None]) -> bool:
    """Whether some camera's set holds several people (the several-people form with ≥ 2 slots)."""
    return any(kp is not None and kp.multi and kp.n_people > 1 for kp in sets)


def stack_people(sets: Sequence[KeypointSet | None], frames: Int[np.ndarray, " frames"],
                 ) -> Float[np.ndarray, "cams frames people joints 3"]:
    """Per-camera sets (either form; ``None``: camera missing) on the frame grid ``frames`` as
    ``[C, T, P, J, 3]`` float64, ``P`` the most slots of any camera; absent frames, cameras and
    slots are NaN with confidence 0."""
    present = [kp for kp in sets if kp is not None]
    J = present[0].keypoints.shape[-2] if present else 0
    P = max([kp.n_people for kp in present] + [1])
    out = np.full((len(sets), len(frames), P, J, 3), np.nan)
    out[..., 2] = 0.0
    for c, kp in enumerate(sets):
        if kp is None or not len(kp) or not len(frames):
            continue
        pos = np.clip(np.searchsorted(frames, kp.frame_index), 0, len(frames) - 1)
        rows = np.flatnonzero(frames[pos] == kp.frame_index)
        people = kp.people()
        out[c, pos[rows], :people.shape[1]] = people[rows]
    return out


def on_frames(kp: KeypointSet, frames: Int[np.ndarray, " frames"]) -> KeypointSet:
    """``kp`` (either form) placed on the frame grid ``frames`` (absent frames: nobody)."""
    T = len(frames)
    pos = np.clip(np.searchsorted(frames, kp.frame_index), 0, max(T - 1, 0))
    rows = np.flatnonzero(frames[pos] == kp.frame_index) if T else np.zeros(0, np.int64)

    def place(a, conf):
        if a is None:
            return None
        out = np.full((T,) + a.shape[1:], np.nan, dtype=np.float32)
        if conf:
            out[..., 2] = 0.0
        out[pos[rows]] = a[rows]
        return out

    pid = None
    if kp.person_id is not None:
        pid = np.full((T,) + kp.person_id.shape[1:], -1, np.int64)
        pid[pos[rows]] = kp.person_id[rows]
    return KeypointSet(place(kp.keypoints, True), np.asarray(frames, np.int64), kp.layout,
                       place(kp.keypoints_3d, False), place(kp.bbox, False), pid)


def subject_sets(rig, sets: Sequence[KeypointSet | None], frames: Int[np.ndarray, " frames"], fps: float,
                 rule: SubjectRule = SubjectRule(), params: AssociationParams = AssociationParams(),
                 where: str = "") -> tuple[list[KeypointSet | None], Identity]:
    """The subject's detections of every camera, on ``frames``.

    Args:
        rig: the session's rig (the sets' camera order); sets: per-camera sets (either form);
            frames ``[T]``; fps: the recording's frame rate; rule, params: the subject rule and
            the association's settings; where: the recording, for warnings.

    Returns:
        ``(single-person sets on frames, None where a camera has no set; the Identity)``.
    """
    layout = next(kp.layout for kp in sets if kp is not None)
    people = stack_people(sets, frames)
    ident = identify(rig, people, layout, frames, fps, rule, params, where)
    out = [None if kp is None else on_frames(kp, frames).select_people(ident.subject_slot[c])
           for c, kp in enumerate(sets)]
    return out, ident


def identity_meta(ident: Identity, frames: Int[np.ndarray, " frames"]) -> dict[str, np.ndarray]:
    """The identity decisions as members of a triangulation file: ``subject_slot [C, T]``,
    ``person_track [C, T, P]`` (int16, −1: none), ``identity_frame_index [T]``, ``subject_track``
    and ``subject_rule``."""
    return dict(subject_slot=ident.subject_slot.astype(np.int16), person_track=ident.person_track.astype(np.int16),
                identity_frame_index=np.asarray(frames, np.int64), subject_track=np.array(int(ident.subject)),
                subject_rule=np.array(str(ident.rule)))
