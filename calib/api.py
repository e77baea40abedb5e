"""``calibrate``: board videos/images from every camera → a calibrated :class:`mvbench.Rig`."""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from calib.boards import Board, parse_board
from calib.bundle import bundle_adjust
from calib.detect import Detections, detect_all
from calib.extrinsics import board_poses, chain_cameras, initial_board_world, relative_poses
from calib.frames import FrameSource
from calib.intrinsics import calibrate_intrinsics, coverage_fraction, select_views
from calib.report import CalibrationReport, CameraReport
from mvbench.camera import Camera, Rig, rodrigues_to_matrix
from mvbench.errors import InputError

MIN_VIEWS = 4  # fewer detections than this and calibrateCamera is not trustworthy


def calibrate(board: "str | Board", camera_sources: Mapping[str, str], intrinsics_only: bool = False,
              max_frames: int | None = None, world: str = "board", world_frame: int | None = None,
              max_intrinsic_views: int = 40, fit_intrinsics: bool = True, loss: str = "soft_l1",
              workers: int | None = None, progress: Callable[[int, int], None] | None = None,
              detections: Detections | None = None) -> tuple[Rig, CalibrationReport]:
    """Calibrate a rig from synchronised board footage.

    Args:
        board: a board spec (``charuco:7x5:60:45:DICT_6X6_250``, ``checkerboard:6x5:60``) or Board.
        camera_sources: camera name → video file, image folder or glob, in rig order; frame i
            of every source must show the same instant.
        intrinsics_only: calibrate each camera alone (poses left at the identity).
        max_frames: search at most this many frames per camera, spread evenly.
        world: ``"board"`` — world = the board at ``world_frame`` (origin at the centre of its
            corner grid, z up out of the printed face, x along the board's columns, so a board
            lying on the mat gives the mat plane z = 0); or ``"camera0"``.
        world_frame: frame index for ``world="board"``; default the earliest frame seen by the
            most cameras.
        max_intrinsic_views: views per camera for the initial ``cv2.calibrateCamera``.
        fit_intrinsics: refine intrinsics in the bundle adjustment (default) or hold them.
        loss: robust loss of the bundle adjustment.
        workers: detection threads (default all cores).
        progress: called as ``progress(frames_just_done, total_frames)`` during detection.
        detections: reuse earlier detections instead of reading the sources.

    Returns:
        ``(rig, report)``; ``rig.metadata["error"]`` is the RMS reprojection error in px.

    Raises:
        InputError: unreadable source, no/too few boards in a camera (naming it and the frames
            searched), cameras that never share a board view with the rest.
    """
    board = parse_board(board)
    if world not in ("board", "camera0"):
        raise InputError(None, f"world must be 'board' or 'camera0', got {world!r}")
    if not camera_sources:
        raise InputError(None, "no cameras given")
    paths = dict(camera_sources)
    if detections is None:
        sources = {}
        for name, path in paths.items():
            try:
                sources[name] = FrameSource(path)
            except InputError as exc:
                raise InputError(exc.path, f"camera {name}: {exc.problem}") from None
        total = len(sources) * min(s.n_frames if max_frames is None else min(s.n_frames, max_frames)
                                   for s in sources.values())
        det = detect_all(board, sources, max_frames=max_frames, workers=workers,
                         progress=None if progress is None else (lambda n: progress(n, total)))
    else:
        det = detections
    names, C = det.names, len(det.names)
    seen = det.seen
    obj = board.object_points

    for c, name in enumerate(names):
        n = int(seen[c].sum())
        if n < MIN_VIEWS:
            hint = (f"; ChArUco markers were found in {det.partial[c]} frames but no corners were interpolated: "
                    f"does the board spec {board.spec!r} (size, dictionary, legacy pattern) match the printed board?"
                    if det.partial[c] else f"; check that the board spec {board.spec!r} matches the printed board")
            what = "no board found" if n == 0 else f"the board was found in only {n} frame(s)"
            raise InputError(paths.get(name), f"camera {name}: {what} in {det.searched[c]} frames searched"
                                              f"{_short_video_hint(det, c, sources if detections is None else None)}{hint}")

    K = np.zeros((C, 3, 3))
    dist = np.zeros((C, 5))
    reports = []
    kept = []
    for c, name in enumerate(names):
        views = select_views(obj, det.corners[c], det.sizes[c], max_intrinsic_views)
        K[c], dist[c], rms, views = calibrate_intrinsics(obj, det.corners[c], det.sizes[c], views)
        kept.append(views)
        reports.append(CameraReport(name, int(det.searched[c]), int(seen[c].sum()), int(det.partial[c]),
                                    coverage_fraction(det.corners[c], det.sizes[c]), int(len(views)), rms, rms))

    if intrinsics_only:
        n_obs = np.array([np.isfinite(det.corners[c, kept[c], :, 0]).sum() for c in range(C)])
        err = float(np.sqrt(np.sum(n_obs * np.array([r.rms_px for r in reports]) ** 2) / n_obs.sum()))
        cams = [Camera(n, det.sizes[c], K[c], dist[c], np.eye(3), np.zeros(3)) for c, n in enumerate(names)]
        return (Rig(cams, {"units": "mm", "error": err}),
                CalibrationReport(board.spec, reports, err, intrinsics_only=True, world="none"))

    # ---- extrinsics ----------------------------------------------------------------------
    R_cb = np.full(det.corners.shape[:2] + (3, 3), np.nan)
    t_cb = np.full(det.corners.shape[:2] + (3,), np.nan)
    ok = np.zeros(seen.shape, bool)
    for c in range(C):
        R_cb[c], t_cb[c], ok[c] = board_poses(obj, det.corners[c], K[c], dist[c])
    count, R_ij, t_ij = relative_poses(R_cb, t_cb, ok)
    R_cw, t_cw, labels = chain_cameras(count, R_ij, t_ij, root=0)
    if len(set(labels)) > 1:
        main = labels[0]
        lonely = [n for n, lab in zip(names, labels) if lab != main]
        raise InputError(None, f"camera(s) {', '.join(lonely)} never share a board view (same frame) with "
                               f"{', '.join(n for n, lab in zip(names, labels) if lab == main)}; "
                               "film the board where they overlap")
    n_pts = np.isfinite(det.corners[..., 0]).sum(-1)
    rv_b, t_b, frame_seen = initial_board_world(R_cw, t_cw, R_cb, t_cb, ok, n_pts)
    used = np.where(frame_seen)[0]
    corners = np.where(ok[..., None, None], det.corners, np.nan)[:, used]
    # poses first with the intrinsics held (well conditioned, cheap), then everything together
    ba = bundle_adjust(obj, corners, K, dist, R_cw, t_cw, rv_b[used], t_b[used], fit_intrinsics=False, loss=loss)
    if fit_intrinsics:
        ba = bundle_adjust(obj, corners, ba.K, ba.dist, ba.R, ba.t, ba.board_rvec, ba.board_t,
                           fit_intrinsics=True, loss=loss)

    R_w, t_w = ba.R, ba.t
    chosen_frame = None
    if world == "board":
        n_cams = ok[:, used].sum(0)
        k = int(np.argmax(n_cams)) if world_frame is None else _frame_position(det.frames[used], world_frame)
        chosen_frame = int(det.frames[used][k])
        R_wb = rodrigues_to_matrix(ba.board_rvec[k])
        A = np.diag([1.0, -1.0, -1.0]) @ R_wb.T  # cam0-world → board frame turned face-up
        b = -A @ ba.board_t[k] - np.diag([1.0, -1.0, -1.0]) @ obj.mean(0)
        # X_c = R X_w + t with X_w = A^T (X_new - b)
        R_w = np.einsum("cij,kj->cik", ba.R, A)
        t_w = ba.t - np.einsum("cij,j->ci", R_w, b)

    cams = [Camera(n, det.sizes[c], ba.K[c], ba.dist[c], R_w[c], t_w[c]) for c, n in enumerate(names)]
    for c, rep in enumerate(reports):
        m = (ba.cam_index == c) & ba.inlier
        rep.rms_px = float(np.sqrt(np.mean(np.sum(ba.residuals_px[m] ** 2, 1)))) if m.any() else float("nan")
        rep.observations = int(m.sum())
    rig = Rig(cams, {"units": "mm", "error": ba.rms_px})
    report = CalibrationReport(board.spec, reports, ba.rms_px, frames_used=int(len(used)),
                               shared_frames=int((ok[:, used].sum(0) >= 2).sum()), world=world,
                               world_frame=chosen_frame, outliers=int((~ba.inlier).sum()))
    return rig, report


def _short_video_hint(det, c: int, sources) -> str:
    """Why camera ``c`` may have been searched over fewer frames than it has: its own video is cut
    (fewer frames decoded than sampled), or another camera's shorter video limited every camera's
    search (frames are searched over the shortest source). Names the camera at fault."""
    names, F = det.names, det.corners.shape[1]
    if det.searched[c] < F:
        return (f" (its video is cut: only {det.searched[c]} of the {F} sampled frames could be decoded; "
                f"re-export it)")
    cut = [n for k, n in enumerate(names) if det.searched[k] < F]
    if cut:
        return f" (camera {', '.join(cut)} has a cut video, which limits the frames compared)"
    if sources:
        lengths = {n: sources[n].n_frames for n in names}
        short = min(lengths, key=lengths.get)
        if lengths[short] < lengths[names[c]] and short != names[c]:
            return (f" (only the first {lengths[short]} of its {lengths[names[c]]} frames were searched: camera "
                    f"{short}'s video is that short; give it full-length footage)")
    return ""


def _frame_position(frames: np.ndarray, frame: int) -> int:
    hit = np.where(frames == frame)[0]
    if not len(hit):
        raise InputError(None, f"world frame {frame} has no board seen by any camera (or was not sampled)")
    return int(hit[0])
