"""``calibrate``: board videos/images from every camera → a calibrated :class:`mvbench.Rig`."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np

from mvbench._settings import resolve
from calib.boards import Board, parse_board
from calib.bundle import MAX_FRAMES, BundleParams, BundleResult, RigEstimate, bundle_adjust, select_frames
from calib.detect import Detections, detect_all, suggest_board
from calib.extrinsics import board_poses, chain_cameras, choose_sides, initial_board_world, relative_poses
from calib.frames import FrameSource, sample_indices
from calib.intrinsics import calibrate_intrinsics, choose_model, coverage_fraction, select_views
from calib.quality import corners_missed, covered_area, coverage_warning, region_rms, view_residuals
from calib.report import CalibrationReport, CameraReport
from mvbench import validation
from mvbench.camera import Camera, Rig
from mvbench.rotations import rotvec_to_matrix
from mvbench.errors import InputError

MIN_VIEWS = 4  # fewer detections than this and calibrateCamera is not trustworthy
MAX_RMS_PX = 1.5  # a camera whose final RMS exceeds this is an error unless accepted
VIEW_OUTLIER = 3.0  # a view whose RMS exceeds this x its camera's median (and 1 px) is dropped
SUGGEST_FRAMES = 3  # frames tried with the neighbouring boards when a camera finds none


def parse_world(world: str, world_frame: int | None = None) -> tuple[str, object]:
    """``--world`` → ``(kind, arg)``.

    Forms: ``board`` (the board at the earliest frame seen by the most cameras, or at
    ``world_frame``), ``board-at:FRAME``, ``board-seen-by:N`` (the first frame whose board N or
    more cameras see), ``camera:NAME`` (that camera's frame) and ``camera0`` (the first camera's).
    """
    w = str(world).strip()
    if w == "board":
        return ("board-at", int(world_frame)) if world_frame is not None else ("board", None)
    if w == "camera0":
        return "camera", 0
    kind, sep, arg = w.partition(":")
    if sep and kind in ("board-at", "board-seen-by"):
        try:
            val = int(arg)
        except ValueError:
            val = -1
        if val < (0 if kind == "board-at" else 1):
            raise InputError(
                None,
                f"--world {w!r}: expected {kind}:{'FRAME' if kind == 'board-at' else 'N'} with a "
                f"{'frame index' if kind == 'board-at' else 'camera count ≥ 1'}",
            )
        return kind, val
    if sep and kind == "camera" and arg:
        return "camera", arg
    raise InputError(
        None, f"--world must be board, board-at:FRAME, board-seen-by:N, camera:NAME or camera0; got {w!r}"
    )


@dataclasses.dataclass(frozen=True)
class CalibrationParams:
    """How :func:`calibrate` solves: the world, the lens model, the bundle adjustment and the
    RMS a camera may have.

    Attributes:
        intrinsics_only: calibrate each camera alone (poses left at the identity).
        world: see :func:`parse_world`. Board worlds: origin at the centre of the board's corner
            grid at that frame, z up out of the printed face, x along the board's columns — a
            board lying on the mat gives the mat plane z = 0. Camera worlds: that camera's frame.
            The scale comes from the board's size only.
        world_frame: frame index for ``world="board"`` (same as ``board-at:FRAME``).
        distortion: ``auto`` (:func:`calib.intrinsics.choose_model`), ``k1``, ``k1k2``, ``k3``,
            ``rational`` or ``fisheye``.
        max_intrinsic_views: views per camera for the initial ``cv2.calibrateCamera``.
        fit_intrinsics: refine intrinsics in the bundle adjustment (default) or hold them.
        loss: robust loss of the bundle adjustment (:class:`calib.bundle.BundleParams`).
        max_bundle_frames: the bundle adjustment refines the rig on at most this many board frames,
            chosen to cover every camera's image and give each camera its views
            (:func:`calib.bundle.select_frames`); the intrinsic calibration and the report's coverage
            use every detection.
        max_rms_px: a camera whose final RMS exceeds this is an error...
        accept_high_rms: ...unless this is set (the report still says so).
    """

    intrinsics_only: bool = False
    world: str = "board"
    world_frame: int | None = None
    distortion: str = "auto"
    max_intrinsic_views: int = 40
    fit_intrinsics: bool = True
    loss: str = "soft_l1"
    max_bundle_frames: int = MAX_FRAMES
    max_rms_px: float = MAX_RMS_PX
    accept_high_rms: bool = False


def calibrate(
    board: "str | Board",
    camera_sources: Mapping[str, str],
    params: CalibrationParams | None = None,
    *,
    detections: Detections | None = None,
    max_frames: int | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    **settings: Any,
) -> tuple[Rig, CalibrationReport]:
    """Calibrate a rig from synchronised board footage.

    Args:
        board: a board spec (``charuco:7x5:60:45:DICT_6X6_250``, ``checkerboard:6x5:60``) or Board.
        camera_sources: camera name → video file, image folder or glob, in rig order; frame i
            of every source must show the same instant.
        params: the solver's settings (:class:`CalibrationParams`; None: its defaults).
        detections: reuse earlier detections instead of reading the sources.
        max_frames: search at most this many frames per camera, spread evenly.
        workers: detection threads (default all cores).
        progress: called as ``progress(frames_just_done, total_frames)`` during detection.
        **settings: fields of :class:`CalibrationParams` that replace those of ``params``
            (``world="camera0"``, ``distortion="k1k2"``, ``intrinsics_only=True``, ...).

    Example:
        ``calibrate(spec, sources, world="board-at:40")`` and
        ``calibrate(spec, sources, CalibrationParams(world="board-at:40"))`` are the same.

    Returns:
        ``(rig, report)``; ``rig.metadata["error"]`` is the RMS reprojection error in px.
        ``report.detections`` and ``report.bundle`` keep the arrays the figures are drawn from.

    Raises:
        InputError: unreadable source, no/too few boards in a camera (naming it, the frames
            searched and — when a neighbouring grid is found instead — the board the footage
            shows), cameras that never share a board view with the rest, a camera whose RMS is
            above ``max_rms_px``.
        TypeError: ``params`` is not a :class:`CalibrationParams`, or a keyword is none of its fields.
    """
    p = resolve(CalibrationParams, params, settings)
    board = parse_board(board)
    world_kind, world_arg = parse_world(p.world, p.world_frame)
    if not camera_sources:
        raise InputError(None, "no cameras given")
    paths = dict(camera_sources)
    sources: dict[str, FrameSource] = {}
    if detections is None:
        _check_distinct_sources(paths)
        for name, path in paths.items():
            try:
                sources[name] = FrameSource(path)
            except InputError as exc:
                raise InputError(exc.path, f"camera {name}: {exc.problem}") from None
            n_frames = sources[name].n_frames
            if 0 < n_frames < MIN_VIEWS:  # too short to calibrate whatever it shows (0: length unknown)
                raise InputError(
                    path,
                    f"camera {name}: the footage has only {n_frames} frame(s); a calibration "
                    f"needs the board in ≥ {MIN_VIEWS} views per camera (film longer, or give "
                    f"more images)",
                )
        total = len(sources) * min(
            s.n_frames if max_frames is None else min(s.n_frames, max_frames) for s in sources.values()
        )
        det = detect_all(
            board,
            sources,
            max_frames=max_frames,
            workers=workers,
            progress=None if progress is None else (lambda n: progress(n, total)),
        )
    else:
        det = detections
    names, C = det.names, len(det.names)
    if world_kind == "camera" and isinstance(world_arg, str) and world_arg not in names:
        raise InputError(
            None, f"--world camera:{world_arg}: no camera of that name (cameras: {', '.join(names)})"
        )
    seen = det.seen
    obj = board.object_points

    for c, name in enumerate(names):
        n = int(seen[c].sum())
        if n < MIN_VIEWS:
            hint = _short_video_hint(det, c, sources if detections is None else None)
            raise InputError(paths.get(name), _too_few_message(board, det, c, n, sources.get(name), hint))

    model = choose_model(p.distortion, seen.sum(1))
    fisheye = model == "fisheye"
    K = np.zeros((C, 3, 3))
    dist = []
    reports = []
    kept = []
    for c, name in enumerate(names):
        views = select_views(obj, det.corners[c], det.sizes[c], p.max_intrinsic_views)
        try:
            K[c], d, rms, views, dropped, per_view = calibrate_intrinsics(
                obj, det.corners[c], det.sizes[c], views, model
            )
        except InputError as exc:
            raise InputError(paths.get(name), f"camera {name}: {exc.problem}") from None
        dist.append(d)
        kept.append(views)
        rep = CameraReport(
            name,
            int(det.searched[c]),
            int(seen[c].sum()),
            int(det.partial[c]),
            coverage_fraction(det.corners[c], det.sizes[c]),
            int(len(views)),
            rms,
            rms,
        )
        rep.detectors = det.method_counts(c)
        rep.rejected = [{"frame": f, "reason": r} for cc, f, r in det.rejected if cc == c]
        rep.dropped_views = [
            {
                "frame": int(det.frames[v]),
                "rms_px": e,
                "reason": "intrinsic calibration: RMS above max(1 px, 4 x median)",
            }
            for v, e in sorted(dropped.items())
        ]
        rep.view_rms_px = {int(det.frames[v]): float(e) for v, e in zip(views, per_view)}
        rep.covered_area = covered_area(det.corners[c], det.sizes[c])
        rep.corners_missed = corners_missed(det.corners[c], det.sizes[c])
        rep.video_rotation_deg = int(getattr(sources.get(name), "rotation_deg", 0))
        rep.from_behind_views = int(sum(n for m, n in rep.detectors.items() if "mirrored" in m))
        reports.append(rep)
    dist = np.stack(dist)
    common = dict(board=board.spec, distortion=model, pattern=getattr(board, "pattern", None))

    if p.intrinsics_only:
        n_obs = np.array([np.isfinite(det.corners[c, kept[c], :, 0]).sum() for c in range(C)])
        err = float(np.sqrt(np.sum(n_obs * np.array([r.rms_px for r in reports]) ** 2) / n_obs.sum()))
        cams = [
            Camera(n, det.sizes[c], K[c], dist[c], np.eye(3), np.zeros(3), fisheye=fisheye)
            for c, n in enumerate(names)
        ]
        for c, rep in enumerate(reports):
            _set_regions(
                rep,
                *view_residuals(obj, det.corners[c, kept[c]], K[c], dist[c], fisheye=fisheye),
                det.sizes[c],
            )
        report = CalibrationReport(cameras=reports, rms_px=err, intrinsics_only=True, world="none", **common)
        report.detections = det
        report.warnings = [w for rep in reports if (w := coverage_warning(rep.name, rep.corners_missed))]
        _check_rms(report, p.max_rms_px, p.accept_high_rms)
        return Rig(cams, {"units": "mm", "error": err}), report

    # ---- extrinsics ----------------------------------------------------------------------
    R_cb = np.full(det.corners.shape[:2] + (3, 3), np.nan)
    t_cb = np.full(det.corners.shape[:2] + (3,), np.nan)
    ok = np.zeros(seen.shape, bool)
    for c in range(C):
        R_cb[c], t_cb[c], ok[c] = board_poses(obj, det.corners[c], K[c], dist[c], fisheye=fisheye)
    if hasattr(board, "other_side") and C > 1:  # a pattern that looks the same from behind (checkerboards)
        alt = np.stack([board.other_side(det.corners[c]) for c in range(C)])
        R_alt, t_alt, ok_alt = np.empty_like(R_cb), np.empty_like(t_cb), np.empty_like(ok)
        for c in range(C):
            R_alt[c], t_alt[c], ok_alt[c] = board_poses(obj, alt[c], K[c], dist[c], fisheye=fisheye)
        behind = choose_sides(R_cb, t_cb, ok, R_alt, t_alt, ok_alt)
        if behind.any():
            det = dataclasses.replace(det, corners=np.where(behind[:, None, None, None], alt, det.corners))
            R_cb[behind], t_cb[behind], ok[behind] = R_alt[behind], t_alt[behind], ok_alt[behind]
        for c in np.where(behind)[0]:
            reports[c].from_behind_views = int(det.seen[c].sum())
    count, R_ij, t_ij = relative_poses(R_cb, t_cb, ok)
    R_cw, t_cw, labels = chain_cameras(count, R_ij, t_ij, root=0)
    if len(set(labels)) > 1:
        main = labels[0]
        lonely = [n for n, lab in zip(names, labels) if lab != main]
        raise InputError(
            None,
            f"camera(s) {', '.join(lonely)} never share a board view (same frame) with "
            f"{', '.join(n for n, lab in zip(names, labels) if lab == main)}; "
            "film the board where they overlap",
        )
    n_pts = np.isfinite(det.corners[..., 0]).sum(-1)
    rv_b, t_b, frame_seen = initial_board_world(R_cw, t_cw, R_cb, t_cb, ok, n_pts)
    used = np.where(frame_seen)[0]
    corners = np.where(ok[..., None, None], det.corners, np.nan)[:, used]
    k_world = _world_position(world_kind, world_arg, det.frames[used], ok[:, used].sum(0))
    pick = select_frames(corners, det.sizes, p.max_bundle_frames, keep=k_world)
    used, corners = used[pick], corners[:, pick]

    held = BundleParams(fit_intrinsics=False, loss=p.loss, model=model)

    def adjust(corners, start=None):
        # poses first with the intrinsics held (well conditioned, cheap), then everything together;
        # the rerun after dropping outlier views starts from the first solution (``start``), where the
        # poses-only stage is not needed (same rig to < 1e-4°, 0.001 mm; ~8 % less calibration CPU)
        if start is None:
            ba = bundle_adjust(obj, corners, RigEstimate(K, dist, R_cw, t_cw, rv_b[used], t_b[used]), held)
        elif not p.fit_intrinsics:
            ba = bundle_adjust(obj, corners, start, held)
        else:
            ba = start
        if p.fit_intrinsics:
            ba = bundle_adjust(obj, corners, ba, held, fit_intrinsics=True)
        return ba

    ba = adjust(corners)
    view_rms = _view_rms(ba, C, len(used))
    bad = _outlier_views(view_rms)
    for c, k in zip(*np.nonzero(bad)):
        med = float(np.nanmedian(view_rms[c]))
        reports[c].dropped_views.append(
            {
                "frame": int(det.frames[used[k]]),
                "rms_px": float(view_rms[c, k]),
                "reason": f"bundle adjustment: RMS above {VIEW_OUTLIER:g} x the camera's "
                f"median {med:.3f} px and 1 px",
            }
        )
    if bad.any():
        corners = corners.copy()
        corners[bad] = np.nan
        ba = adjust(corners, start=ba)
        view_rms = _view_rms(ba, C, len(used))

    R_w, t_w = ba.R, ba.t
    chosen_frame = None
    n_cams = ok[:, used].sum(0)
    if world_kind.startswith("board"):
        k = int(np.searchsorted(pick, k_world))  # the world's frame, always among those bundled
        chosen_frame = int(det.frames[used][k])
        R_wb = rotvec_to_matrix(ba.board_rvec[k])
        A = np.diag([1.0, -1.0, -1.0]) @ R_wb.T  # cam0-world → board frame turned face-up
        b = -A @ ba.board_t[k] - np.diag([1.0, -1.0, -1.0]) @ obj.mean(0)
        # X_c = R X_w + t with X_w = A^T (X_new - b)
        R_w = np.einsum("cij,kj->cik", ba.R, A)
        t_w = ba.t - np.einsum("cij,j->ci", R_w, b)
    else:
        r = world_arg if isinstance(world_arg, int) else names.index(world_arg)
        R_w = np.einsum("cij,kj->cik", ba.R, ba.R[r])  # R_c R_r^T
        t_w = ba.t - np.einsum("cij,j->ci", R_w, ba.t[r])

    cams = [
        Camera(n, det.sizes[c], ba.K[c], ba.dist[c], R_w[c], t_w[c], fisheye=fisheye)
        for c, n in enumerate(names)
    ]
    for c, rep in enumerate(reports):
        m = (ba.cam_index == c) & ba.inlier
        rep.rms_px = float(np.sqrt(np.mean(np.sum(ba.residuals_px[m] ** 2, 1)))) if m.any() else float("nan")
        rep.observations = int(m.sum())
        rep.view_rms_px = {
            int(det.frames[used[k]]): float(view_rms[c, k]) for k in np.where(np.isfinite(view_rms[c]))[0]
        }
        _set_regions(rep, ba.observed_px[m], ba.residuals_px[m], det.sizes[c])
    rig = Rig(cams, {"units": "mm", "error": ba.rms_px})
    validation.check_rig_triangulable(rig, None)
    world_name = {"board": "board", "board-at": "board", "board-seen-by": "board"}.get(world_kind, "camera")
    report = CalibrationReport(
        cameras=reports,
        rms_px=ba.rms_px,
        frames_used=int(len(used)),
        shared_frames=int((n_cams >= 2).sum()),
        world=world_name
        if world_name == "board"
        else f"camera:{names[world_arg] if isinstance(world_arg, int) else world_arg}",
        world_frame=chosen_frame,
        outliers=int((~ba.inlier).sum()),
        **common,
    )
    report.detections, report.bundle, report.frames_bundled = det, ba, det.frames[used]
    report.warnings = [w for rep in reports if (w := coverage_warning(rep.name, rep.corners_missed))]
    _check_rms(report, p.max_rms_px, p.accept_high_rms)
    return rig, report


def _set_regions(rep: CameraReport, observed: np.ndarray, residuals: np.ndarray, size) -> None:
    """The camera's residual RMS per image region (:func:`calib.quality.region_rms`) into ``rep``."""
    rms, counts = region_rms(observed, residuals, size)
    rep.region_rms_px = [[None if not np.isfinite(v) else float(v) for v in row] for row in rms]
    rep.region_points = counts.tolist()


def _check_distinct_sources(paths: Mapping[str, str]) -> None:
    """Two cameras given the same video (or folder, or glob) cannot be calibrated into a rig."""
    from pathlib import Path

    seen: dict[str, str] = {}
    for name, path in paths.items():
        key = str(path) if any(ch in str(path) for ch in "*?[") else str(Path(path).resolve())
        if key in seen:
            raise InputError(
                path,
                f"cameras {seen[key]} and {name} are given the same footage: each camera needs "
                "its own video of the board (two views of one footage cannot triangulate)",
            )
        seen[key] = name


def _view_rms(ba: BundleResult, C: int, F: int) -> np.ndarray:
    """``[C, F]`` RMS of each view's inlier residuals (NaN: no inliers)."""
    sq = np.sum(ba.residuals_px**2, 1)
    m = ba.inlier
    tot = np.zeros((C, F))
    n = np.zeros((C, F))
    np.add.at(tot, (ba.cam_index[m], ba.frame_index[m]), sq[m])
    np.add.at(n, (ba.cam_index[m], ba.frame_index[m]), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(tot / np.maximum(n, 1)), np.nan)


def _outlier_views(view_rms: np.ndarray) -> np.ndarray:
    """``[C, F]`` views whose RMS is above ``VIEW_OUTLIER`` x their camera's median and 1 px."""
    med = np.nanmedian(np.where(np.isfinite(view_rms), view_rms, np.nan), axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        return np.isfinite(view_rms) & (view_rms > np.maximum(VIEW_OUTLIER * med, 1.0))


def _check_rms(report: CalibrationReport, limit: float, accept: bool) -> None:
    high = [c for c in report.cameras if not c.rms_px <= limit]
    report.high_rms = [c.name for c in high]
    if high and not accept:
        worst = ", ".join(f"{c.name} {c.rms_px:.2f} px" for c in high)
        raise InputError(
            None,
            f"camera RMS above {limit:g} px ({worst}): check the board spec, the board's "
            "flatness and focus, or pass --accept-high-rms to keep this calibration",
        )


def _too_few_message(
    board: Board, det: Detections, c: int, n: int, source: FrameSource | None, hint: str = ""
) -> str:
    name = det.names[c]
    what = "no board found" if n == 0 else f"the board was found in only {n} frame(s)"
    msg = f"camera {name}: {what} in {det.searched[c]} frames searched{hint}"
    if n == 0 and source is not None:
        idx = sample_indices(source.n_frames, SUGGEST_FRAMES)
        frames = [g for _, g in source.read(idx)]
        shown = board.other_dictionary(frames) if hasattr(board, "other_dictionary") else None
        if shown is not None:
            name, k, hits = shown
            spec = board.spec.replace(board.dictionary, name)
            again = parse_board(spec)
            fits = sum(bool(again.usable(again.detect_frame(g).corners)) for g in frames)
            tail = (
                f"; with it the board is found in {fits} of {len(frames)} frames: try --board {spec}"
                if fits
                else f"; give the printed board's spec with {name}"
            )
            return (
                msg
                + f"; the footage shows {name} markers ({k} found in {hits} of {len(frames)} frames tried), "
                f"not the board spec's {board.dictionary}" + tail
            )
        hit = suggest_board(board, frames)
        if hit is not None:
            cand, k = hit
            return (
                msg
                + f"; the footage shows a {cand.spec} board instead (found in {k} of {len(frames)} frames "
                f"tried; COLSxROWS counts inner corners for checkerboards, squares for ChArUco)"
            )
    reasons = sorted({r.split(": ", 1)[-1] for cc, _, r in det.rejected if cc == c})
    if det.partial[c] and not hasattr(board, "dictionary"):
        return msg + f"; a grid was found but rejected in {det.partial[c]} frames ({'; '.join(reasons[:3])})"
    if det.partial[c]:
        return msg + (
            f"; ChArUco markers were found in {det.partial[c]} frames but no corners were interpolated: "
            f"does the board spec {board.spec!r} (size, dictionary, legacy pattern) match the printed board?"
        )
    return msg + f"; check that the board spec {board.spec!r} matches the printed board"


def _short_video_hint(det, c: int, sources) -> str:
    """Why camera ``c`` may have been searched over fewer frames than it has: its own video is cut
    (fewer frames decoded than sampled), or another camera's shorter video limited every camera's
    search (frames are searched over the shortest source). Names the camera at fault."""
    names, F = det.names, det.corners.shape[1]
    if det.searched[c] < F:
        return (
            f" (its video is cut: only {det.searched[c]} of the {F} sampled frames could be decoded; "
            f"re-export it)"
        )
    cut = [n for k, n in enumerate(names) if det.searched[k] < F]
    if cut:
        return f" (camera {', '.join(cut)} has a cut video, which limits the frames compared)"
    if sources:
        lengths = {n: sources[n].n_frames for n in names}
        short = min(lengths, key=lengths.get)
        if lengths[short] < lengths[names[c]] and short != names[c]:
            return (
                f" (only the first {lengths[short]} of its {lengths[names[c]]} frames were searched: camera "
                f"{short}'s video is that short; give it full-length footage)"
            )
    return ""


def _world_position(world_kind: str, world_arg, frames: np.ndarray, n_cams: np.ndarray) -> int | None:
    """Position in ``frames`` of the board frame that defines a board world (None for camera worlds):
    the earliest seen by the most cameras, ``board-at:FRAME``'s, or the first seen by N cameras."""
    if not world_kind.startswith("board"):
        return None
    if world_kind == "board":
        return int(np.argmax(n_cams))
    if world_kind == "board-at":
        return _frame_position(frames, world_arg)
    hit = np.where(n_cams >= world_arg)[0]
    if not len(hit):
        raise InputError(
            None,
            f"--world board-seen-by:{world_arg}: no frame's board is seen by {world_arg} "
            f"cameras (at most {int(n_cams.max())})",
        )
    return int(hit[0])


def _frame_position(frames: np.ndarray, frame: int) -> int:
    hit = np.where(frames == frame)[0]
    if not len(hit):
        raise InputError(None, f"world frame {frame} has no board seen by any camera (or was not sampled)")
    return int(hit[0])
