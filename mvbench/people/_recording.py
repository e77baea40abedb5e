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


def stack_people(
    sets: Sequence[KeypointSet | None],
    frames: Int[np.ndarray, " frames"],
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
        out[c, pos[rows], : people.shape[1]] = people[rows]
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
    return KeypointSet(
        place(kp.keypoints, True),
        np.asarray(frames, np.int64),
        kp.layout,
        place(kp.keypoints_3d, False),
        place(kp.bbox, False),
        pid,
    )


def select_subject(
    sets: Sequence[KeypointSet | None],
    frames: Int[np.ndarray, " frames"],
    slots: Int[np.ndarray, "cams frames"],
) -> list[KeypointSet | None]:
    """Each camera's set (either form) on ``frames``, reduced to the slot ``slots[c]`` chose in
    each frame (−1: nobody), as single-person sets (``None`` stays ``None``)."""
    return [
        None if kp is None else on_frames(kp, frames).select_people(np.asarray(slots[c]))
        for c, kp in enumerate(sets)
    ]


def subject_sets(
    rig,
    sets: Sequence[KeypointSet | None],
    frames: Int[np.ndarray, " frames"],
    fps: float,
    rule: SubjectRule = SubjectRule(),
    params: AssociationParams = AssociationParams(),
    where: str = "",
) -> tuple[list[KeypointSet | None], Identity]:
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
    return select_subject(sets, frames, ident.subject_slot), ident


def identity_meta(ident: Identity, frames: Int[np.ndarray, " frames"]) -> dict[str, np.ndarray]:
    """The identity decisions as members of a triangulation file: ``subject_slot [C, T]``,
    ``person_track [C, T, P]`` (int16, −1: none), ``identity_frame_index [T]``, ``subject_track``
    and ``subject_rule``."""
    return dict(
        subject_slot=ident.subject_slot.astype(np.int16),
        person_track=ident.person_track.astype(np.int16),
        identity_frame_index=np.asarray(frames, np.int64),
        subject_track=np.array(int(ident.subject)),
        subject_rule=np.array(str(ident.rule)),
    )


_MEMO: dict = {}  # (recording path, source, rule, file digests) -> (frames, sets, identity); a few entries


def subject_detections(
    recording,
    source: str,
    rule: SubjectRule | None = None,
) -> tuple[Int[np.ndarray, " frames"], list[KeypointSet | None], Identity | None]:
    """The subject's detections of a recording's ``source``, for every camera, on the union of
    the cameras' frames: what a model source or a box source needs when the files hold several
    people (crops, boxes around the subject, never around "the most confident person").

    The association runs once per process for the files' current contents (digests) and rule.
    Single-person files come back as read (``identity`` None).

    Args:
        recording: a :class:`~mvbench.cohort.Recording`; source: its keypoint source.
        rule: the subject rule (default: the session's ``[people] subject``, else the smallest).

    Returns:
        ``(frames [T], per-camera single-person sets on frames (None: no file), identity | None)``.

    Raises:
        InputError: a file is unreadable, or several people in a single-camera session (no rig to
            tell them apart with).
    """
    from mvbench._digest import file_digest
    from mvbench.errors import InputError
    from mvbench.people._identify import parse_subject

    session = recording.session
    rule = rule if rule is not None else parse_subject(session.subject_rule, session.path / "session.toml")
    paths = [recording.keypoint_path(source, cam) for cam in session.cameras]
    key = (str(recording.path), source, str(rule), tuple(file_digest(p) for p in paths))
    hit = _MEMO.get(key)
    if hit is not None:
        return hit
    sets = [recording.load(source, cam) if p.is_file() else None for cam, p in zip(session.cameras, paths)]
    present = [kp for kp in sets if kp is not None]
    frames = (
        np.unique(np.concatenate([kp.frame_index for kp in present])) if present else np.zeros(0, np.int64)
    )
    ident = None
    if needs_association(sets):
        if len(session.cameras) < 2:
            where = next(p for p, kp in zip(paths, sets) if kp is not None and kp.multi)
            raise InputError(
                where,
                "holds several people, but one camera cannot tell which is the subject (the "
                "association needs ≥ 2 calibrated cameras): keep the subject's detections only",
            )
        sets, ident = subject_sets(session.rig(), sets, frames, session.fps, rule, where=recording.id)
    out = (frames, sets, ident)
    if len(_MEMO) > 8:
        _MEMO.clear()
    _MEMO[key] = out
    return out
