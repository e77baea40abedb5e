"""Several people per camera → the subject's detections: association across cameras, tracks over
time, the subject chosen by a rule (the algorithm: :mod:`mvbench.people`)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError
from mvbench.people import _kernels
from mvbench.people._body import bones, body_size_mm, match_joints

#: the subject rules (``--subject``, ``session.toml`` ``subject = ...``)
RULES = ("smallest", "largest", "track:N", "point:X,Y,Z")


@dataclasses.dataclass(frozen=True)
class AssociationParams:
    """How people are matched across cameras and over time.

    Attributes:
        conf_gate: detections' joints with lower confidence take no part.
        agree_px: the agreement (px) two detections' joints must show on average to be one person
            (symmetric epipolar distance), and a detection with its person's 3D point (reprojection).
        cap_px: one joint's contribution to such an average is capped here (a few wrong joints,
            a hand touching the other person, cannot outvote the rest).
        min_joints: joints a detection needs (above ``conf_gate``) to take part.
        gate_mm: a cluster continues a track if their joints are within this mean distance, plus
            ``speed_mm_s`` per second since the track was last seen.
        max_gap_s: a track unseen for longer ends (it can still be re-identified by size).
        size_tol: the largest ``|Δ log size|`` between a cluster and its track (a frame's size is
            noisy: loose, but an adult is ~3× an infant, ``|Δ log| ≈ 1.2``).
        reid_tol: the largest ``|Δ log size|`` between the median sizes of two tracks
            re-identified as one person.
        ambiguous_ratio: two people whose sizes are closer than this ratio cannot be told apart by
            a size rule: a warning names the recording and how to choose.
        min_track_share: tracks seen in fewer than this share of the frames with any person (and
            fewer than 3 frames) are fragments, never chosen as the subject by a size rule.
    """

    conf_gate: float = 0.3
    agree_px: float = 25.0
    cap_px: float = 75.0
    min_joints: int = 4
    gate_mm: float = 250.0
    speed_mm_s: float = 1500.0
    max_gap_s: float = 2.0
    size_tol: float = 0.4
    reid_tol: float = 0.2
    ambiguous_ratio: float = 1.3
    min_track_share: float = 0.05

    def describe(self) -> str:
        return (
            f"association: joints ≥ {self.conf_gate:g} confidence, agreement {self.agree_px:g} px, "
            f"tracks gated at {self.gate_mm:g} mm + {self.speed_mm_s:g} mm/s"
        )


@dataclasses.dataclass(frozen=True)
class SubjectRule:
    """Which person is the subject: ``smallest`` (the infant, default), ``largest``, a track id
    (``track:N``) or the track nearest a world point (``point:X,Y,Z``, mm)."""

    kind: str = "smallest"
    track: int | None = None
    point: tuple[float, float, float] | None = None

    def __str__(self) -> str:
        if self.kind == "track":
            return f"track:{self.track}"
        if self.kind == "point":
            return "point:" + ",".join(f"{v:g}" for v in self.point)
        return self.kind


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_subject(text: str | None, where=None) -> SubjectRule:
    """``smallest`` | ``largest`` | ``track:N`` | ``point:X,Y,Z`` → :class:`SubjectRule`.

    Raises:
        InputError: anything else (naming ``where``: the option or the session.toml).
    """
    s = "smallest" if text is None else str(text).strip().lower()
    if s in ("smallest", "infant"):
        return SubjectRule("smallest")
    if s in ("largest",):
        return SubjectRule("largest")
    m = re.fullmatch(r"track:(\d+)", s)
    if m:
        return SubjectRule("track", track=int(m.group(1)))
    m = re.fullmatch(rf"point:({_NUM}),({_NUM}),({_NUM})", s.replace(" ", ""))
    if m:
        return SubjectRule("point", point=tuple(float(v) for v in m.groups()))
    raise InputError(
        where, f"subject {text!r} is not one of {', '.join(RULES)} (e.g. track:2, point:0,0,100)"
    )


@dataclasses.dataclass
class Track:
    """One person followed over a recording.

    Attributes:
        id: 1, 2, … in order of first appearance.
        frames: frames with this person's 3D cluster.
        first_frame, last_frame: frame numbers.
        cameras: mean number of cameras per frame that saw the person (in its clusters).
        size_mm: median height-like size (:func:`mvbench.people._body.body_size_mm`).
        reproj_px: mean reprojection error of its detections onto its 3D joints (px, capped).
        centre: ``[3]`` median of its joints' centroid, world mm.
    """

    id: int
    frames: int
    first_frame: int
    last_frame: int
    cameras: float
    size_mm: float
    reproj_px: float
    centre: np.ndarray

    COLUMNS = (
        "track",
        "first_frame",
        "last_frame",
        "frames",
        "cameras",
        "size_mm",
        "reproj_px",
        "centre_x_mm",
        "centre_y_mm",
        "centre_z_mm",
        "subject",
    )


@dataclasses.dataclass
class Identity:
    """The people of a recording and which one is the subject.

    Attributes:
        person_track: ``[C, T, P]`` int32, each detection's track id (−1: not associated).
        subject_slot: ``[C, T]`` int32, the slot holding the subject in each camera and frame (−1).
        tracks: the :class:`Track` list (ids 1…).
        subject: the subject's track id (−1: nobody found).
        rule: the rule that chose it.
        warnings: lines for the user (an ambiguous choice, a missing track).
    """

    person_track: Int[np.ndarray, "cams frames people"]
    subject_slot: Int[np.ndarray, "cams frames"]
    tracks: list[Track]
    subject: int
    rule: SubjectRule
    warnings: list[str]

    def tracks_csv(self) -> str:
        """The tracks table: :attr:`Track.COLUMNS`, one row per track."""
        lines = [",".join(Track.COLUMNS)]
        for tr in self.tracks:
            lines.append(
                ",".join(
                    [
                        str(tr.id),
                        str(tr.first_frame),
                        str(tr.last_frame),
                        str(tr.frames),
                        f"{tr.cameras:.2f}",
                        f"{tr.size_mm:.1f}",
                        f"{tr.reproj_px:.2f}",
                        *(f"{v:.1f}" for v in tr.centre),
                        "1" if tr.id == self.subject else "0",
                    ]
                )
            )
        return "\n".join(lines) + "\n"

    def describe(self) -> str:
        """One line: the tracks found and the subject chosen."""
        if self.subject < 0:
            return f"subject ({self.rule}): nobody associated across ≥ 2 cameras"
        tr = next(t for t in self.tracks if t.id == self.subject)
        main = [t for t in self.tracks if t.frames >= 3]
        others = ", ".join(f"{t.id} ({t.size_mm:.0f} mm, {t.frames} frames)" for t in main if t.id != tr.id)
        return f"subject ({self.rule}): track {tr.id}, size {tr.size_mm:.0f} mm, in {tr.frames} frames" + (
            f"; other people: track {others}" if others else ""
        )


def _essentials(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``[C, C, 3, 3]``: ``E[a, b] = [t_ab]× R_ab`` with ``x_bᵀ E x_a = 0`` (normalised coordinates)."""
    C = len(R)
    E = np.zeros((C, C, 3, 3))
    for a in range(C):
        for b in range(C):
            if a == b:
                continue
            Rab = R[b] @ R[a].T
            tab = t[b] - Rab @ t[a]
            tx = np.array([[0, -tab[2], tab[1]], [tab[2], 0, -tab[0]], [-tab[1], tab[0], 0]])
            E[a, b] = tx @ Rab
    return E


def _prepare(rig, sub: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """``[C, ..., 3]`` detections → ``(xn [C, ..., 2]`` undistorted normalised coordinates,
    ``w [C, ...]`` confidence where at least ``gate`` and the lens has an answer, else 0)."""
    C = sub.shape[0]
    if rig.fisheye.any():  # the fisheye model: the lens module's own (numpy) inverse
        conf = np.nan_to_num(sub[..., 2].astype(np.float64))
        ok = (conf >= gate) & np.isfinite(sub[..., :2]).all(-1)
        with np.errstate(invalid="ignore"):
            xn = rig.undistort(np.where(ok[..., None], sub[..., :2], np.nan))
        ok &= np.isfinite(xn).all(-1)
        return np.ascontiguousarray(np.where(ok[..., None], xn, 0.0)), np.ascontiguousarray(
            np.where(ok, conf, 0.0)
        )
    K = rig.K
    intr = np.ascontiguousarray(np.stack([K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 0, 1]], -1))
    flat = np.ascontiguousarray(sub.reshape(C, -1, 3))
    if flat.dtype not in (np.float32, np.float64):
        flat = flat.astype(np.float64)
    xn = np.empty(flat.shape[:2] + (2,))
    w = np.empty(flat.shape[:2])
    _kernels.prepare_detections(
        flat, float(gate), intr, np.ascontiguousarray(rig.dist, dtype=np.float64), xn, w
    )
    return xn.reshape(sub.shape[:-1] + (2,)), w.reshape(sub.shape[:-1])


def associate(
    rig,
    people: Float[np.ndarray, "cams frames people joints 3"],
    layout: str,
    params: AssociationParams = AssociationParams(),
):
    """Cross-view association of every frame.

    Args:
        rig: the :class:`~mvbench.camera.Rig` (``C`` cameras, the arrays' order).
        people: ``[C, T, P, J, 3]`` x px, y px, confidence (NaN-padded slots).
        layout: the keypoints' layout.

    Returns:
        ``(node_cluster [T, C, P], points [T, K, A, 3], n_members [T, K], reproj [T, K], joints [A])``:
        each detection's cluster in its frame (−1), each cluster's 3D joints ``joints`` of the
        layout (world mm), its detections and their mean reprojection error (px).
    """
    kp = np.asarray(people)
    C, T, P = kp.shape[:3]
    joints = match_joints(layout)
    xn, w = _prepare(rig, np.take(kp, joints, axis=3), params.conf_gate)  # [C, T, P, A, 2], [C, T, P, A]
    R, tv = np.ascontiguousarray(rig.R), np.ascontiguousarray(rig.t)
    centers = np.ascontiguousarray(-np.einsum("cji,cj->ci", R, tv))
    focal = np.ascontiguousarray(0.5 * (rig.K[:, 0, 0] + rig.K[:, 1, 1]))
    K = max(1, (C * P) // 2)
    node_cluster = np.empty((T, C, P), np.int64)
    points = np.empty((T, K, len(joints), 3))
    n_members = np.empty((T, K), np.int64)
    reproj = np.empty((T, K))
    if T and C >= 2 and P:
        _kernels.associate_frames(
            xn,
            w,
            R,
            tv,
            centers,
            focal,
            _essentials(R, tv),
            float(params.agree_px),
            float(params.cap_px),
            int(params.min_joints),
            int(min(params.min_joints, 3)),
            node_cluster,
            points,
            n_members,
            reproj,
        )
    else:
        node_cluster[:] = -1
        points[:] = np.nan
        n_members[:] = 0
        reproj[:] = np.nan
    return node_cluster, points, n_members, reproj, joints


def identify(
    rig,
    people: Float[np.ndarray, "cams frames people joints 3"],
    layout: str,
    frame_index: Int[np.ndarray, " frames"],
    fps: float,
    rule: SubjectRule = SubjectRule(),
    params: AssociationParams = AssociationParams(),
    where: str = "",
) -> Identity:
    """Associate, track and choose the subject of one recording.

    Args:
        rig: the :class:`~mvbench.camera.Rig`; people ``[C, T, P, J, 3]``; layout; frame_index
            ``[T]`` (its spacing and ``fps`` give the tracks' time); rule: :class:`SubjectRule`.
        where: the recording, for the warnings.

    Returns:
        :class:`Identity`.

    Raises:
        InputError: ``track:N`` names a track that does not exist (naming ``where``).
    """
    C, T, P = np.shape(people)[:3]
    node_cluster, points, n_members, reproj, joints = associate(rig, people, layout, params)
    ends, adult = bones(layout, joints)
    size = body_size_mm(points, ends, adult)  # [T, K]
    size = np.where(n_members >= 2, size, np.nan)
    times = np.asarray(frame_index, dtype=np.float64) / float(fps)
    track_of = np.empty(n_members.shape, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_size = np.log(size)
    n_tracks = 0
    if T:
        n_tracks = _kernels.link_tracks(
            points,
            n_members,
            log_size,
            times,
            float(params.gate_mm),
            float(params.speed_mm_s),
            float(params.max_gap_s),
            float(params.size_tol),
            track_of,
        )
    track_of = _reidentify(track_of, n_tracks, log_size, params)
    tracks, ids = _summarise(track_of, frame_index, points, n_members, reproj, size)
    # detections → their cluster's track (renumbered 1… by first appearance)
    cluster_track = np.where(track_of >= 0, ids[np.maximum(track_of, 0)], -1)  # [T, K]
    flat = node_cluster.reshape(T, -1)
    tk = np.where(flat >= 0, np.take_along_axis(cluster_track, np.maximum(flat, 0), axis=1), -1)
    person_track = np.ascontiguousarray(tk.reshape(T, C, P).transpose(1, 0, 2)).astype(np.int32)  # [C, T, P]
    subject, warnings = choose_subject(tracks, rule, T, where, params)
    hit = person_track == subject
    subject_slot = np.where(hit.any(-1), hit.argmax(-1), -1).astype(np.int32)
    if subject < 0:
        subject_slot[:] = -1
    return Identity(person_track, subject_slot, tracks, subject, rule, warnings)


def _reidentify(
    track_of: np.ndarray, n_tracks: int, log_size: np.ndarray, params: AssociationParams
) -> np.ndarray:
    """Join tracks that never coexist and agree in size (a person who left and came back, or was
    lost behind the other one): greedily, the closest sizes first. Tracks of fewer than 3 frames
    are left as they are."""
    if n_tracks < 2:
        return track_of
    T = track_of.shape[0]
    seen = np.zeros((n_tracks, T), bool)
    t_idx, k_idx = np.nonzero(track_of >= 0)
    seen[track_of[t_idx, k_idx], t_idx] = True
    med = np.full(n_tracks, np.nan)
    ls = log_size[t_idx, k_idx]
    tid = track_of[t_idx, k_idx]
    for i in range(n_tracks):  # a handful of tracks: a short loop over tracks, not frames
        v = ls[(tid == i) & np.isfinite(ls)]
        if v.size:
            med[i] = np.median(v)
    long = np.flatnonzero((seen.sum(1) >= 3) & np.isfinite(med))
    parent = np.arange(n_tracks)
    pairs = sorted((abs(med[a] - med[b]), a, b) for i, a in enumerate(long) for b in long[i + 1 :])
    for d, a, b in pairs:
        if d > params.reid_tol:
            break
        ra, rb = parent[a], parent[b]
        if ra == rb:
            continue
        ma, mb = seen[parent == ra].any(0), seen[parent == rb].any(0)
        if (ma & mb).any():
            continue
        parent[parent == rb] = ra
    return np.where(track_of >= 0, parent[np.maximum(track_of, 0)], -1)


def _summarise(track_of, frame_index, points, n_members, reproj, size) -> tuple[list[Track], np.ndarray]:
    """The :class:`Track` list (ids 1… by first frame) and the map from kernel ids to them."""
    n = int(track_of.max()) + 1 if track_of.size else 0
    ids = np.full(max(n, 1), -1, np.int64)
    t_idx, k_idx = np.nonzero(track_of >= 0)  # row-major: frames in order
    tid = track_of[t_idx, k_idx]
    if not tid.size:
        return [], ids
    pts = points[t_idx, k_idx]  # [M, A, 3]: the clusters that belong to a track
    ok = np.isfinite(pts).all(-1)
    cnt = ok.sum(-1)
    centre = np.where(ok[..., None], pts, 0.0).sum(1) / np.maximum(cnt, 1)[:, None]
    centre[cnt == 0] = np.nan
    order = np.argsort(tid, kind="stable")  # each track's clusters together, in frame order
    bounds = np.flatnonzero(np.diff(tid[order])) + 1
    groups = np.split(order, bounds)
    groups.sort(key=lambda g: (t_idx[g[0]], tid[g[0]]))  # by first appearance
    fi = np.asarray(frame_index)
    tracks = []
    for new, g in enumerate(groups, start=1):  # one entry per track: a handful
        ids[tid[g[0]]] = new
        tt = t_idx[g]
        s = size[tt, k_idx[g]]
        s = s[np.isfinite(s)]
        c = centre[g]
        c = c[np.isfinite(c).all(-1)]
        tracks.append(
            Track(
                id=new,
                frames=int(len(np.unique(tt))),
                first_frame=int(fi[tt[0]]),
                last_frame=int(fi[tt[-1]]),
                cameras=float(n_members[tt, k_idx[g]].mean()),
                size_mm=float(np.median(s)) if s.size else float("nan"),
                reproj_px=float(np.nanmean(reproj[tt, k_idx[g]])),
                centre=np.median(c, axis=0) if len(c) else np.full(3, np.nan),
            )
        )
    return tracks, ids


def choose_subject(
    tracks: list[Track],
    rule: SubjectRule,
    n_frames: int,
    where: str = "",
    params: AssociationParams = AssociationParams(),
) -> tuple[int, list[str]]:
    """The subject's track id by ``rule`` (−1 when no track qualifies) and warnings.

    A size rule considers the tracks seen in at least 3 frames and ``params.min_track_share`` of
    the frames holding anyone. Where people are closer in size than ``params.ambiguous_ratio`` to
    the rule's choice, the one seen most (frames × cameras) among them is chosen, and a warning
    names them and how to choose.

    Raises:
        InputError: ``track:N`` with no such track.
    """
    warnings: list[str] = []
    if rule.kind == "track":
        if not any(t.id == rule.track for t in tracks):
            have = ", ".join(f"{t.id} ({t.size_mm:.0f} mm, {t.frames} frames)" for t in tracks) or "none"
            raise InputError(
                where or None,
                f"subject track:{rule.track} does not exist (tracks: {have}); see the "
                f"tracks table written beside the triangulation",
            )
        return int(rule.track), warnings
    frames_any = max((t.frames for t in tracks), default=0)
    need = max(3, int(np.ceil(params.min_track_share * frames_any)))
    cand = [t for t in tracks if t.frames >= need and np.isfinite(t.size_mm)]
    if not cand:
        return -1, [f"{where}: nobody was associated across ≥ 2 cameras in ≥ {need} frames; no subject"]
    if rule.kind == "point":
        p = np.asarray(rule.point)
        dist = [float(np.linalg.norm(t.centre - p)) if np.isfinite(t.centre).all() else np.inf for t in cand]
        return cand[int(np.argmin(dist))].id, warnings
    cand.sort(key=lambda t: t.size_mm, reverse=rule.kind == "largest")
    first = cand[0]
    alike = [
        t
        for t in cand
        if max(t.size_mm, first.size_mm) / min(t.size_mm, first.size_mm) < params.ambiguous_ratio
    ]
    best = max(alike, key=lambda t: (t.frames * t.cameras, -t.id))  # of those alike: the one seen most
    if len(alike) > 1:
        sizes = ", ".join(
            f"track {t.id}: {t.size_mm:.0f} mm, {t.frames} frames × {t.cameras:.1f} cameras" for t in alike
        )
        warnings.append(
            f"{where}: people too alike in size for the '{rule}' rule ({sizes}); chose track {best.id}, "
            f"the one seen most — check the tracks table and choose with --subject track:N or "
            f'point:X,Y,Z (or [people] subject = "..." in session.toml)'
        )
    return best.id, warnings
