"""A session's recordings triangulated into their files: what ``mvbench triangulate`` runs.

:func:`triangulate_recordings` checks the settings and every existing output, then, under the
session's writer lock (:mod:`mvbench._lock`), runs :func:`triangulate_recording` on each
recording with keypoints of the source: read (every ``stride``-th frame), the subject's
detections where a camera saw several people (:mod:`mvbench.people`), the cameras stacked onto
one frame axis, triangulated, optionally smoothed over time, and written as
``<recording>/triangulated/<source>.npz`` (``docs/formats.md``) with the per-camera table
``<source>.cameras.csv`` (and ``<source>.tracks.csv`` with several people). Nothing is printed:
the results carry what the command line says.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mvbench.errors import InputError
from mvbench.triangulation._diagnostics import CameraDiagnostics
from mvbench.triangulation._params import METHODS, SOLVES, TriangulationParams
from mvbench.triangulation._temporal import MAX_GAP_S
from mvbench.triangulation._triangulate import Triangulation
from mvbench.triangulation.recording import FailureCounts

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Recording
    from mvbench.people import Identity, SubjectRule


@dataclasses.dataclass(frozen=True)
class RecordingTriangulation:
    """One recording triangulated and written by :func:`triangulate_recording`.

    Attributes:
        recording: the recording's id (``subject/session/recording``).
        source: the keypoint source triangulated.
        params: the settings it was made with.
        triangulation: what was written: ``points [T, J, 3]`` world mm, on the regular grid of its
            frames when smoothed over time.
        frame_index: ``[T]`` the frame numbers of ``triangulation``.
        counts: its failed points (:func:`~mvbench.triangulation.failure_counts`).
        diagnostics: the per-camera table (:func:`~mvbench.triangulation.camera_diagnostics`).
        identity: with several people per camera, who was taken as the subject (``None`` otherwise).
        path: the ``.npz`` written.
        cameras_csv: the per-camera table written beside it.
        tracks_csv: the tracks table written beside it (``None`` without ``identity``).
        settings: the ``settings`` line recorded in the file.
        triangulate_s: seconds the triangulation itself took (not reading, smoothing or writing).
        total_s: seconds for the whole recording, reading to writing.
    """

    recording: str
    source: str
    params: TriangulationParams
    triangulation: Triangulation
    frame_index: np.ndarray
    counts: FailureCounts
    diagnostics: CameraDiagnostics
    identity: Identity | None
    path: Path
    cameras_csv: Path
    tracks_csv: Path | None
    settings: str
    triangulate_s: float
    total_s: float

    @property
    def points_per_s(self) -> float:
        """Counted points triangulated per second."""
        return self.counts.points / max(self.triangulate_s, 1e-9)

    @property
    def summary(self) -> str:
        """The recording's line in ``mvbench triangulate``'s output: sizes, rate, method, failures, file."""
        cnt = self.counts
        never = (
            f"; {cnt.never_detected} of {cnt.joints} keypoints never detected by {self.source} (not counted)"
            if cnt.never_detected
            else ""
        )
        return (
            f"{self.recording}: {len(self.frame_index)} frames × {cnt.joints} keypoints, {cnt.points:,} "
            f"points at {self.points_per_s:,.0f} points/s ({self.params.describe()}); {cnt.failed} failed "
            f"({cnt.too_few_cameras} with < 2 usable cameras, {cnt.degenerate} degenerate){never} "
            f"→ {self.path}"
        )


@dataclasses.dataclass(frozen=True)
class TriangulationRun:
    """What :func:`triangulate_recordings` did.

    Attributes:
        recordings: one :class:`RecordingTriangulation` per recording, in the session's order.
        warmup_s: seconds the compiled kernels took to load (or compile) before the first recording.
    """

    recordings: list[RecordingTriangulation]
    warmup_s: float


@dataclasses.dataclass(frozen=True)
class SessionOptions:
    """How :func:`triangulate_recordings` runs over a session (``mvbench triangulate``'s options
    besides the method).

    Attributes:
        stride: keep frames with ``frame_index % stride == 0``.
        temporal_hz: the cutoff of the optional temporal smoothing and gap filling, Hz (``None``:
            none, the published protocol).
        max_gap_s: with ``temporal_hz``: the longest gap filled, s.
        subject: with several people per camera, the subject rule of every session
            (:func:`mvbench.people.parse_subject`; ``None``: the session's ``[people] subject``).
        default_subject: the rule of a session without its own when ``subject`` is not given, or a
            function returning it (called only then: ``mvbench triangulate`` says where it came from).
        force: replace files made with other settings.
        wait: when another run holds the session's writer lock, wait for it instead of raising.
    """

    stride: int = 1
    temporal_hz: float | None = None
    max_gap_s: float = MAX_GAP_S
    subject: str | None = None
    default_subject: str | Callable[[], str | None] | None = None
    force: bool = False
    wait: bool = False


def settings_line(
    params: TriangulationParams,
    stride: int = 1,
    temporal_hz: float | None = None,
    max_gap_s: float = MAX_GAP_S,
) -> str:
    """The ``settings`` line of a triangulation file: the method and every setting that shapes the
    file (``mvbench triangulate`` replaces a file made with another line only with ``--force``).

    >>> settings_line(TriangulationParams(), stride=10)
    'robust published (σ 150 mm, gate 0.5, homogeneous DLT); stride 10'
    """
    line = f"{params.describe()}; stride {stride}"
    if temporal_hz is not None:
        line += f"; temporal smoothing {temporal_hz:g} Hz, gaps ≤ {max_gap_s:g} s filled"
    return line


def triangulate_recording(
    recording: Recording,
    rig: Rig,
    source: str,
    params: TriangulationParams = TriangulationParams(),
    *,
    stride: int = 1,
    temporal_hz: float | None = None,
    max_gap_s: float = MAX_GAP_S,
    subject: SubjectRule | None = None,
) -> RecordingTriangulation:
    """Triangulate one recording's ``source`` keypoints across ``rig`` and write its files,
    replacing any there.

    Args:
        recording: the recording (:class:`mvbench.cohort.Recording`); every camera of its session
            is read.
        rig: the session's rig (camera ``c`` is the session's ``c``-th camera).
        source: the keypoint source folder (``keypoints/<source>/``).
        params: how to triangulate.
        stride: keep frames with ``frame_index % stride == 0``.
        temporal_hz: the cutoff of the optional temporal smoothing and gap filling, Hz (``None``:
            none, the published protocol); the file is then on the regular grid of its frames.
        max_gap_s: with ``temporal_hz``: the longest gap filled, s.
        subject: with several people per camera, the rule that picks the subject (default: the
            session's ``[people] subject``, else the smallest person).

    Returns:
        :class:`RecordingTriangulation`.

    Raises:
        InputError: a camera's keypoint file is missing or corrupt, layouts differ, or the subject
            rule does not parse (each naming the file).
    """
    from mvbench import _atomic
    from mvbench.people import identity_meta, needs_association, parse_subject, subject_sets
    from mvbench.triangulation._diagnostics import camera_diagnostics
    from mvbench.triangulation._io import write_triangulation
    from mvbench.triangulation._triangulate import triangulate
    from mvbench.triangulation.recording import (
        diagnostics_csv,
        failure_counts,
        on_grid,
        smooth_on_grid,
        stack_cameras,
    )

    start = time.perf_counter()
    session = recording.session
    kpsets = {}
    for cam in session.cameras:
        kp = recording.load(source, cam)  # InputError naming the file when missing or corrupt
        if stride > 1:
            kp = kp.select_frames(kp.frame_index % stride == 0)
        kpsets[cam] = kp
    settings = settings_line(params, stride, temporal_hz, max_gap_s)
    ident = None
    if needs_association(list(kpsets.values())):  # several people: keep the subject's detections
        rule = (
            subject
            if subject is not None
            else parse_subject(session.subject_rule, session.path / "session.toml")
        )
        frames = np.unique(np.concatenate([kp.frame_index for kp in kpsets.values()]))
        chosen, ident = subject_sets(
            rig, list(kpsets.values()), frames, session.fps, rule, where=recording.id
        )
        kpsets = dict(zip(kpsets, chosen))
        settings = f"{settings}; subject {rule}"
    kp2d, frames, layout = stack_cameras(kpsets, lambda n: recording.keypoint_path(source, n))
    id_frames = frames
    t0 = time.perf_counter()
    tri = triangulate(rig, kp2d, params)
    dt = time.perf_counter() - t0
    if temporal_hz is not None:
        tri, grid = smooth_on_grid(tri, frames, session.fps, temporal_hz, max_gap_s)
        kp2d, frames = on_grid(kp2d, frames, grid), grid
    out = recording.path / "triangulated" / f"{source}.npz"
    write_triangulation(
        out,
        tri,
        frames,
        layout,
        rig.names,
        params,
        stride=stride,
        temporal_hz=np.nan if temporal_hz is None else temporal_hz,
        settings=settings,
        **({} if ident is None else identity_meta(ident, id_frames)),
    )
    diag = camera_diagnostics(rig, kp2d, tri, params.conf_gate)
    csv_path = out.with_name(f"{source}.cameras.csv")
    _atomic.write_text(csv_path, diagnostics_csv(diag))
    tracks_path = None
    if ident is not None:
        tracks_path = out.with_name(f"{source}.tracks.csv")
        _atomic.write_text(tracks_path, ident.tracks_csv())
    return RecordingTriangulation(
        recording=recording.id,
        source=source,
        params=params,
        triangulation=tri,
        frame_index=frames,
        counts=failure_counts(kp2d, tri),  # joints no camera ever detects are not failures
        diagnostics=diag,
        identity=ident,
        path=out,
        cameras_csv=csv_path,
        tracks_csv=tracks_path,
        settings=settings,
        triangulate_s=dt,
        total_s=time.perf_counter() - start,
    )


def triangulate_recordings(
    target: str | Path,
    source: str,
    params: TriangulationParams = TriangulationParams(),
    options: SessionOptions = SessionOptions(),
    *,
    on_start: Callable[[], None] | None = None,
    on_ready: Callable[[float], None] | None = None,
    on_recording: Callable[[RecordingTriangulation], None] | None = None,
) -> TriangulationRun:
    """Triangulate every recording of a session that has ``source`` keypoints (or the one
    recording ``target`` names) with :func:`triangulate_recording`.

    Every setting, the recordings and every existing output are checked before anything is
    written: a file made with another :func:`settings_line` is not replaced without
    ``options.force``.

    Args:
        target: a session folder (all its recordings) or one recording folder.
        source: the keypoint source to triangulate.
        params: how to triangulate.
        options: the frames, the temporal smoothing, the subject rule, ``force`` and ``wait``
            (:class:`SessionOptions`).
        on_start: called once everything has been checked, before the compiled kernels load (the
            command line says there that numba may compile).
        on_ready: called with the seconds the kernels took to load, before the first recording.
        on_recording: called with each recording's result once its files are written.

    Returns:
        :class:`TriangulationRun`.

    Raises:
        InputError: a setting out of range (naming its command-line option), no recording with
            ``source`` keypoints, an output that cannot be written, a file made with other settings
            (without ``force``), another run triangulating the session (without ``wait``), or a
            bad input file (naming it).
    """
    from mvbench._lock import writer_lock
    from mvbench._outputs import check_output
    from mvbench.cohort import resolve_recordings
    from mvbench.people import parse_subject
    from mvbench.triangulation._io import read_triangulation
    from mvbench.triangulation._triangulate import triangulate
    from mvbench.validation import PREDICT_HINT

    stride, temporal_hz, max_gap_s, subject = (
        options.stride,
        options.temporal_hz,
        options.max_gap_s,
        options.subject,
    )
    default_subject = options.default_subject
    _check(params, temporal_hz, max_gap_s)
    if subject is not None:
        parse_subject(subject, "--subject")  # a typo fails before any work
    session, recordings = resolve_recordings(target)
    if temporal_hz is not None and not temporal_hz < session.fps / 2:
        raise InputError(
            None,
            f"--temporal {temporal_hz:g} Hz must be below half the frame rate "
            f"({session.fps:g} fps in {session.path / 'session.toml'}: < {session.fps / 2:g} Hz)",
        )
    if subject is None and session.subject_rule is None:
        session.subject_rule = default_subject() if callable(default_subject) else default_subject
    rule = parse_subject(
        subject if subject is not None else session.subject_rule,
        "--subject" if subject is not None else session.path / "session.toml",
    )
    rig = session.rig()
    todo = [r for r in recordings if (r.path / "keypoints" / source).is_dir()]
    if not todo:
        videos = [r for r in recordings if (r.path / "videos").is_dir()]
        raise InputError(
            target,
            f"no recording with keypoints/{source}/"
            + (f"; {len(videos)} have videos/: {PREDICT_HINT}" if videos else ""),
        )
    for rec in todo:  # a read-only cohort, a file named triangulated: one line before any work
        check_output(rec.path / "triangulated", "the output folder", "dir")
    settings = settings_line(params, stride, temporal_hz, max_gap_s)
    with writer_lock(
        session.path,
        "mvbench triangulate",
        wait=options.wait,
        name=".mvbench.triangulate.lock",
        what=f"the triangulations of {session.path}",
    ):
        for rec in todo:  # check every existing output before writing any, so nothing is half-done
            out = rec.path / "triangulated" / f"{source}.npz"
            if out.exists() and not options.force:
                try:
                    old = str(read_triangulation(out)[1].get("settings", ""))
                except InputError:
                    old = "(unreadable)"
                if old not in (settings, f"{settings}; subject {rule}"):
                    raise InputError(
                        out,
                        f"made with other settings ({old or 'not recorded'}); "
                        f"pass --force to replace it with: {settings}",
                    )
        if on_start is not None:
            on_start()
        # load (or compile) the kernels before timing, so points/s is the triangulation's own rate
        t0 = time.perf_counter()
        triangulate(rig, np.zeros((len(rig), 1, 3)), method=params.method, solve=params.solve)
        warmup_s = time.perf_counter() - t0
        if on_ready is not None:
            on_ready(warmup_s)
        done = []
        for rec in todo:
            result = triangulate_recording(
                rec,
                rig,
                source,
                params,
                stride=stride,
                temporal_hz=temporal_hz,
                max_gap_s=max_gap_s,
                subject=rule,
            )
            done.append(result)
            if on_recording is not None:
                on_recording(result)
    return TriangulationRun(done, warmup_s)


def _check(params: TriangulationParams, temporal_hz: float | None, max_gap_s: float) -> None:
    """The settings' ranges, each error naming the command-line option."""
    if params.method not in METHODS:
        raise InputError(None, f"--method must be one of {', '.join(METHODS)}, got {params.method!r}")
    if params.solve not in SOLVES:
        raise InputError(None, f"--solve must be one of {', '.join(SOLVES)}, got {params.solve!r}")
    if not params.sigma_mm > 0:  # σ ≤ 0 weights every pair to nothing: every point fails, silently
        raise InputError(None, f"--sigma-mm must be > 0 mm, got {params.sigma_mm:g}")
    if not 0.0 <= params.conf_gate <= 1.0:
        raise InputError(None, f"--conf-gate must be a confidence in [0, 1], got {params.conf_gate:g}")
    if params.sigma_px is not None and not params.sigma_px > 0:
        raise InputError(None, f"--sigma-px must be > 0 px (or left out: adaptive), got {params.sigma_px:g}")
    if not max_gap_s >= 0:
        raise InputError(None, f"--max-gap-s must be ≥ 0 s, got {max_gap_s:g}")
    if temporal_hz is not None and not temporal_hz > 0:
        raise InputError(None, f"--temporal must be a cutoff frequency > 0 Hz, got {temporal_hz}")
