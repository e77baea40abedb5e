"""The 3D reference of a recording: robust triangulation of the reference source's 2D keypoints
at the sampled frames, cached on disk.

Cache: ``CACHE/reference/<subject>__<session>__<recording>.npz`` (uncompressed, the triangulated
joints only; files of the earlier compressed full-layout form are still read) holding the arrays and a key — a
hash of the reference files' contents (:mod:`mvbench._digest`), the calibration file's bytes and the parameters.
A file whose key does not match is recomputed, so a changed input is never served stale.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Bool, Float, Int

from mvbench import _atomic, _digest, validation
from mvbench._digest import file_digest
from mvbench._npz import NpzMembers
from mvbench.errors import InputError
from mvbench.evaluate.sampling import sampled_frames, stack_cameras
from mvbench.layouts import get_layout, joint_set
from mvbench.triangulation import TriangulationParams

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Recording

CACHE_VERSION = 4  # bumped when the triangulation or what is cached with it changes (3: homogeneous DLT,
# adaptive σ_px; 4: the whole-file checks of validate among its problems)


@dataclasses.dataclass(frozen=True)
class ReferenceParams:
    """How the reference is built.

    Attributes:
        source: keypoint source folder of the reference model (``sapiens``).
        stride: frame sampling stride.
        refine, sigma_mm, conf_gate: the robust triangulation's settings (:class:`TriangulationParams`;
            its defaults, the published protocol), kept as fields of their own so that the cache key
            (:func:`reference_key`) names each.
        joints: named joint set triangulated (the 3D metrics use core13 ⊂ nonfacial).
        subject: with several people per camera, the rule that picks the subject
            (:func:`mvbench.people.parse_subject`); ``None``: the session's ``[people] subject``,
            else the smallest person (the infant).
    """

    source: str = "sapiens"
    stride: int = 10
    refine: bool = TriangulationParams.refine
    sigma_mm: float = TriangulationParams.sigma_mm
    conf_gate: float = TriangulationParams.conf_gate
    joints: str = "nonfacial"
    subject: str | None = None

    def subject_rule(self, recording: Recording):
        """The :class:`~mvbench.people.SubjectRule` for ``recording``'s session."""
        from mvbench.people import parse_subject

        s = recording.session
        return parse_subject(
            self.subject if self.subject is not None else s.subject_rule,
            "--subject" if self.subject is not None else s.path / "session.toml",
        )

    @property
    def triangulation(self) -> TriangulationParams:
        """The robust triangulation the reference is built with."""
        return TriangulationParams(
            method="robust", sigma_mm=self.sigma_mm, conf_gate=self.conf_gate, refine=self.refine
        )

    @property
    def method(self) -> str:
        """The line naming the triangulation method and its settings (written with the tables)."""
        return self.triangulation.describe()


@dataclasses.dataclass
class Reference:
    """A recording's triangulated reference.

    Attributes:
        key: the cache key it was built under.
        frame_index: ``[T]`` sampled frame numbers.
        layout: the reference layout.
        points: ``[T, J, 3]`` world mm in the full reference layout; NaN where fewer than 2 cameras
            (and for joints outside ``ReferenceParams.joints``).
        confidence: ``[T, J]`` the triangulation's 3D confidence (NaN where no point).
        n_cameras: ``[T, J]`` cameras used.
        problems: ``[(camera, problem)]`` met while reading.
        from_cache: whether it was loaded rather than computed.
        subject_slot: ``[C, T]`` with several people per camera, the slot of the subject in each
            camera's file and frame (−1: not seen); ``None`` for single-person files.
    """

    key: str
    frame_index: np.ndarray
    layout: str
    points: np.ndarray
    confidence: np.ndarray
    n_cameras: np.ndarray
    problems: list
    from_cache: bool = False
    subject_slot: np.ndarray | None = None

    @property
    def n_valid_frames(self) -> int:
        """Frames with at least one triangulated keypoint."""
        return int(np.isfinite(self.points).all(-1).any(-1).sum()) if self.points.size else 0


def cache_path(cache_dir: Path, recording: Recording) -> Path:
    s = recording.session
    return Path(cache_dir) / "reference" / f"{s.subject}__{s.name}__{recording.name}.npz"


def _file_stamp(path: Path) -> str:
    return file_digest(path)  # size and content hash, trusted by stat stamp (mvbench._digest)


def reference_key(recording: Recording, params: ReferenceParams) -> str:
    """Hash of the inputs' content digests (the calibration's among them) and the parameters."""
    session = recording.session
    calib = file_digest(session.calibration_path)  # trusted by stat stamp: not re-read per recording
    stamps = {c: _file_stamp(recording.keypoint_path(params.source, c)) for c in session.cameras}
    try:
        rule = str(params.subject_rule(recording))
    except InputError as exc:
        rule = f"<invalid: {exc}>"
    payload = json.dumps(
        {
            "v": CACHE_VERSION,
            "params": dataclasses.asdict(params),
            "cameras": session.cameras,
            "files": stamps,
            "subject": rule,
        },
        sort_keys=True,
    )
    return _digest.key(calib, "|", payload)


def read_reference_2d(
    recording: Recording,
    params: ReferenceParams,
    frames: Int[np.ndarray, " frames"] | None = None,
    subject_slot: Int[np.ndarray, "cams frames"] | None = None,
    rig: Rig | None = None,
    refused: set[str] = frozenset(),
) -> tuple[
    Float[np.ndarray, "cams frames joints 3"],
    Int[np.ndarray, " frames"],
    str,
    Bool[np.ndarray, " cams"],
    list[tuple[str, ...]],
    np.ndarray | None,
]:
    """Read the reference source's files of every camera onto one sampled frame grid.

    Files holding several people are reduced to the subject's detections: by ``subject_slot``
    (``[C, T]`` on ``frames``, from an earlier read) when given, else by the association and
    subject rule of :mod:`mvbench.people` on these frames (with ``rig``; default the session's).
    Cameras in ``refused`` (files the whole-file check refused, reported there) are left out.

    Returns:
        ``(kp2d [C, T, J, 3], frames [T], layout, present [C] bool, problems [(camera, text[, "unusable"])],
        subject_slot [C, T] | None)``. Unreadable or missing files are problems and NaN cameras,
        never exceptions; the subject rule's warnings are problems too.

    Raises:
        InputError: no camera's reference file could be read (nothing to build a reference from).
    """
    cams = recording.session.cameras
    sets, problems = [], []
    for cam in cams:
        path = recording.keypoint_path(params.source, cam)
        if cam in refused:
            sets.append(None)
            continue
        if not path.exists():
            problems.append((cam, f"{path}: reference keypoint file not found"))
            sets.append(None)
            continue
        try:
            # with the frames known (PCK's read), the same read as the reference model's own
            sets.append(
                recording.load(params.source, cam, frames=frames)
                if frames is not None
                else recording.load(params.source, cam, stride=params.stride)
            )
        except InputError as exc:
            problems.append((cam, str(exc), "unusable"))
            sets.append(None)
    layouts = {kp.layout for kp in sets if kp is not None}
    if not layouts:
        raise InputError(
            recording.path / "keypoints" / params.source,
            "no readable reference keypoint file"
            + (f" ({len(refused)} refused: run mvbench validate)" if refused else ""),
        )
    layout = next(kp.layout for kp in sets if kp is not None)
    for i, kp in enumerate(sets):
        if kp is not None and kp.layout != layout:
            problems.append(
                (
                    cams[i],
                    f"{recording.keypoint_path(params.source, cams[i])}: layout {kp.layout} "
                    f"differs from the other cameras' {layout}; camera dropped",
                    "unusable",
                )
            )
            sets[i] = None
    for i in validation.disjoint_cameras([None if kp is None else kp.frame_index for kp in sets]):
        problems.append(
            (
                cams[i],
                f"{recording.keypoint_path(params.source, cams[i])}: 'frame_index' shares no "
                f"frame with the other cameras'; camera dropped (fix its frame numbers)",
                "unusable",
            )
        )
        sets[i] = None
    if frames is None:
        frames = sampled_frames([kp.frame_index for kp in sets if kp is not None], params.stride)
    from mvbench.people import needs_association, select_subject, subject_sets

    slots = None
    if needs_association(sets):
        if subject_slot is not None:
            slots = np.asarray(subject_slot)
            sets = select_subject(sets, frames, slots)
        else:
            sets, ident = subject_sets(
                rig if rig is not None else recording.session.rig(),
                sets,
                frames,
                recording.session.fps,
                params.subject_rule(recording),
                where=recording.id,
            )
            slots = ident.subject_slot
            problems.extend(("", w) for w in ident.warnings)
    kp2d, _ = stack_cameras(sets, frames, layout)
    present = np.array([kp is not None for kp in sets])
    return kp2d, frames, layout, present, problems, slots


def build_reference(
    rig: Rig,
    kp2d: Float[np.ndarray, "cams frames joints 3"],
    layout: str,
    params: ReferenceParams,
) -> tuple[
    Float[np.ndarray, "frames joints 3"], Float[np.ndarray, "frames joints"], Int[np.ndarray, "frames joints"]
]:
    """Triangulate ``kp2d`` ``[C, T, J, 3]`` robustly over ``params.joints``.

    Returns:
        ``(points [T, J, 3], confidence [T, J], n_cameras [T, J])`` in the full layout.
    """
    return _triangulated(rig, kp2d, layout, params)[:3]


def _triangulated(rig: Rig, kp2d: np.ndarray, layout: str, params: ReferenceParams) -> tuple:
    """:func:`build_reference`'s arrays and the camera warnings of its triangulation (the ones
    ``mvbench triangulate`` prints, :meth:`~mvbench.triangulation.CameraDiagnostics.bias_warnings`)."""
    from mvbench.triangulation import camera_diagnostics, suspect_cameras, triangulate

    C, T, J, _ = kp2d.shape
    joints = joint_set(params.joints, layout)
    points = np.full((T, J, 3), np.nan)
    conf = np.full((T, J), np.nan)
    ncam = np.zeros((T, J), dtype=np.int16)
    warnings: list[tuple[str, str]] = []
    if T and joints.size:
        # gathered contiguous and widened once (a strided gather is widened, then copied to flatten)
        sub = np.take(kp2d, joints, axis=2).astype(np.float64)
        with np.errstate(all="ignore"):  # near-singular systems come back NaN and counted, not as warnings
            tri = triangulate(rig, sub, params.triangulation)
            suspects = suspect_cameras(
                rig, sub, tri, params.conf_gate
            )  # the leave-one-out test only where needed
            if suspects:
                warnings = camera_diagnostics(
                    rig, sub, tri, params.conf_gate, leave_one_out=suspects
                ).bias_warnings()
        points[:, joints] = tri.points
        conf[:, joints] = tri.confidence
        ncam[:, joints] = tri.n_cameras
    return points, conf, ncam, warnings


def load_or_build_reference(
    recording: Recording, rig: Rig, params: ReferenceParams, cache_dir: Path | None, key: str | None = None
) -> Reference:
    """The cached reference if its key matches, else triangulate and cache it (``key``: the
    :func:`reference_key` when the caller has already computed it).

    Raises:
        InputError: no reference file of this recording is readable.
    """
    key = key or reference_key(recording, params)
    path = cache_path(cache_dir, recording) if cache_dir is not None else None
    if path is not None and path.exists():
        ref = _read_cache(path, key)
        if ref is not None:
            return ref
    from mvbench.evaluate.filechecks import file_problems, image_sizes

    found, sizes = image_sizes(recording, rig)
    checked, refused = file_problems(
        recording, params.source, sizes, cache_dir
    )  # as validate judges each file
    kp2d, frames, layout, _present, problems, slots = read_reference_2d(
        recording, params, rig=rig, refused=refused
    )
    problems = found + checked + problems
    points, conf, ncam, biased = _triangulated(rig, kp2d, layout, params)
    problems += [(cam, f"{recording.id}: {line}") for cam, line in biased]
    ref = Reference(
        key,
        frames,
        layout,
        points.astype(np.float32),
        conf.astype(np.float32),
        ncam,
        problems,
        subject_slot=slots,
    )
    if path is not None:
        # only the triangulated joints, uncompressed: read back memory-mapped, nothing to decode
        # (the full layout's other joints are NaN / 0 and are filled in on reading)
        joints = joint_set(params.joints, layout).astype(np.int64)
        _atomic.save_npz(
            path,
            compressed=False,
            key=np.array(key),
            frame_index=frames,
            layout=np.array(layout),
            joints=joints,
            points_at=ref.points[:, joints],
            confidence_at=ref.confidence[:, joints],
            n_cameras_at=ncam[:, joints],
            problems=np.array(json.dumps(problems)),
            **({} if slots is None else {"subject_slot": slots.astype(np.int16)}),
        )
    return ref


def _read_cache(path: Path, key: str) -> Reference | None:
    try:
        with NpzMembers(path) as z:
            if str(z.read("key")) != key:
                return None
            frames, layout = z.read("frame_index").astype(np.int64), str(z.read("layout"))
            problems = [tuple(p) for p in json.loads(str(z.read("problems")))]
            if "points_at" in z.names:  # the triangulated joints only: the full layout around them
                joints = z.read("joints")
                T, J = len(frames), len(get_layout(layout))
                points = np.full((T, J, 3), np.nan, dtype=np.float32)
                conf = np.full((T, J), np.nan, dtype=np.float32)
                ncam = np.zeros((T, J), dtype=np.int16)
                points[:, joints] = z.array("points_at")
                conf[:, joints] = z.array("confidence_at")
                ncam[:, joints] = z.array("n_cameras_at")
            else:  # written before the joints were stored apart (compressed, full layout)
                points, conf, ncam = z.read("points"), z.read("confidence"), z.read("n_cameras")
            slots = z.read("subject_slot").astype(np.int64) if "subject_slot" in z.names else None
            return Reference(
                key, frames, layout, points, conf, ncam, problems, from_cache=True, subject_slot=slots
            )
    except Exception:  # noqa: BLE001 - an unreadable cache entry is simply rebuilt
        return None


def read_cached_reference(path: str | Path) -> Reference | None:
    """The reference cached at ``path`` whatever its key (``None`` when unreadable): for tools and tests
    that inspect the cache."""
    try:
        with NpzMembers(path) as z:
            key = str(z.read("key"))
    except Exception:  # noqa: BLE001
        return None
    return _read_cache(Path(path), key)


def cached_problems(cache_dir: Path | None, recording: Recording, key: str) -> list[tuple[str, ...]]:
    """The read problems stored with a cached reference (``[]`` if none is cached under ``key``)."""
    if cache_dir is None:
        return []
    try:
        with NpzMembers(cache_path(cache_dir, recording)) as z:
            return (
                [tuple(p) for p in json.loads(str(z.read("problems")))] if str(z.read("key")) == key else []
            )
    except Exception:  # noqa: BLE001
        return []
