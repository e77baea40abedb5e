"""Calibration from synthetic board footage rendered through a known rig (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

from calib import calibrate, compare_rigs, parse_board
from calib.detect import Detections, detect_images
from calib.synthetic import render_board_images, ring_rig
from mvbench.errors import InputError

SPEC = "charuco:9x6:70:52:DICT_6X6_250"


@pytest.fixture(scope="module")
def small():
    """4 cameras at 960x540, 40 synchronised frames: truth, rendered frames, detections."""
    rig = ring_rig(4, size=(960, 540), seed=1)
    frames = render_board_images(rig, SPEC, n_frames=40, seed=0)
    det = detect_images(parse_board(SPEC), {n: [im for im, _ in v] for n, v in frames.items()})
    return rig, frames, det


def test_detected_corners_match_ground_truth(small):
    rig, frames, det = small
    truth = np.stack([[gt for _, gt in frames[n]] for n in rig.names])  # [C, F, N, 2]
    both = np.isfinite(det.corners[..., 0]) & np.isfinite(truth[..., 0])
    err = det.corners[both] - truth[both]
    assert both.sum() > 2000
    assert np.sqrt(np.mean(np.sum(err**2, -1))) < 0.4
    assert np.abs(err.mean(0)).max() < 0.05  # rendering and detection agree on the pixel convention


def test_calibrate_small_rig_recovers_truth(small):
    rig, _, det = small
    est, rep = calibrate(SPEC, {n: n for n in rig.names}, detections=det)
    err = compare_rigs(est, rig)
    assert err["focal_rel"].max() < 0.003
    assert (
        err["rotation_deg"].max() < 0.3
    )  # 4 cameras x 40 frames at 960x540: looser than the 8-camera target
    assert err["centre_mm"].max() < 3.0
    assert abs(err["scale"] - 1) < 0.002  # the board's known size fixes the scale
    assert est.metadata["error"] == pytest.approx(rep.rms_px) and rep.rms_px < 0.6
    assert [c.name for c in rep.cameras] == rig.names
    assert all(c.detections == int(det.seen[i].sum()) for i, c in enumerate(rep.cameras))
    assert all(0.2 < c.coverage <= 1 for c in rep.cameras)


def test_world_is_the_board_plane_at_the_chosen_frame(small):
    rig, _, det = small
    board = parse_board(SPEC)
    k = int(np.argmax(det.seen.sum(0)))
    est, rep = calibrate(board, {n: n for n in rig.names}, detections=det, world="board", world_frame=k)
    assert rep.world_frame == k
    # the board at frame k lies in z = 0, face up, centred on the origin: project it through the
    # estimated rig and compare with what the cameras detected at that frame
    pts = board.object_points - board.object_points.mean(0)
    pts = pts * [1, -1, -1]
    for c, cam in enumerate(est):
        ok = np.isfinite(det.corners[c, k, :, 0])
        if ok.any():
            assert np.abs(cam.project(pts[ok]) - det.corners[c, k, ok]).max() < 2.0
    assert all(cam.center[2] > 300 for cam in est)  # the cameras look down at the board from above


def test_camera0_world_and_intrinsics_only(small):
    rig, _, det = small
    est, _ = calibrate(SPEC, {n: n for n in rig.names}, detections=det, world="camera0", fit_intrinsics=False)
    np.testing.assert_allclose(est[0].R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(est[0].t, 0, atol=1e-9)
    only, rep = calibrate(SPEC, {n: n for n in rig.names}, detections=det, intrinsics_only=True)
    assert rep.intrinsics_only and rep.rms_px < 0.6
    f_err = [abs(o.K[0, 0] / t.K[0, 0] - 1) for o, t in zip(only, rig)]
    assert max(f_err) < 0.01


def test_settings_as_one_value_or_keywords_are_the_same_calibration(small):
    from calib import BundleParams, CalibrationParams, RigEstimate, bundle_adjust

    rig, _, det = small
    sources = {n: n for n in rig.names}
    by_keywords, _ = calibrate(SPEC, sources, detections=det, world="camera0", fit_intrinsics=False)
    # a value, and a value with a keyword replacing one of its fields
    for params, extra in (
        (CalibrationParams(world="camera0", fit_intrinsics=False), {}),
        (CalibrationParams(world="camera0"), {"fit_intrinsics": False}),
    ):
        est, _ = calibrate(SPEC, sources, params, detections=det, **extra)
        for a, b in zip(est, by_keywords):
            np.testing.assert_array_equal(a.K, b.K)
            np.testing.assert_array_equal(a.R, b.R)
            np.testing.assert_array_equal(a.t, b.t)
    with pytest.raises(TypeError, match="no_such_setting"):
        calibrate(SPEC, sources, detections=det, no_such_setting=1)
    with pytest.raises(TypeError, match="CalibrationParams"):
        calibrate(SPEC, sources, True, detections=det)  # the third argument was intrinsics_only
    start = RigEstimate(
        np.eye(3)[None],
        np.zeros((1, 5)),
        np.eye(3)[None],
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.zeros((1, 3)),
    )
    with pytest.raises(TypeError, match="BundleParams"):
        bundle_adjust(np.zeros((4, 3)), np.full((1, 1, 4, 2), np.nan), start, "huber")
    with pytest.raises(TypeError, match="no_such_setting"):
        bundle_adjust(
            np.zeros((4, 3)), np.full((1, 1, 4, 2), np.nan), start, BundleParams(), no_such_setting=1
        )


def test_disconnected_cameras_are_named(small):
    rig, _, det = small
    corners = det.corners.copy()
    F = corners.shape[1]
    corners[:2, F // 2 :] = np.nan  # cam01, cam02 see only the first half, cam03, cam04 the second
    corners[2:, : F // 2] = np.nan
    split = Detections(det.names, det.sizes, det.frames, corners, det.searched, det.partial)
    with pytest.raises(InputError, match=r"cam03, cam04 never share a board view"):
        calibrate(SPEC, {n: n for n in rig.names}, detections=split)


def test_wrong_dictionary_says_no_board_and_names_camera(small):
    rig, frames, _ = small
    ims = {n: [im for im, _ in frames[n][:8]] for n in rig.names[:2]}
    det = detect_images(parse_board("charuco:9x6:70:52:DICT_4X4_50"), ims)
    with pytest.raises(InputError, match=r"camera cam01: no board found in 8 frames searched.*board spec"):
        calibrate("charuco:9x6:70:52:DICT_4X4_50", {n: n for n in ims}, detections=det)


def test_wrong_grid_reports_markers_without_corners(small):
    rig, frames, _ = small
    ims = {n: [im for im, _ in frames[n][:8]] for n in rig.names[:2]}
    det = detect_images(parse_board("charuco:5x4:70:52:DICT_6X6_250"), ims)
    assert det.partial.sum() > 0
    with pytest.raises(InputError, match=r"markers were found in \d+ frames but no corners"):
        calibrate("charuco:5x4:70:52:DICT_6X6_250", {n: n for n in ims}, detections=det)


@pytest.mark.slow
def test_eight_camera_full_resolution_targets():
    """Issue 4 targets: 8 cameras at 1080p, ~0.5 px RMS corner noise (render noise plus
    0.35 px per axis added to the detections): focal within 0.3 %, rotation within 0.1°, centres
    within 3 mm after a similarity alignment, RMS below 0.6 px."""
    rig = ring_rig(8, size=(1920, 1080), seed=3)
    frames = render_board_images(rig, SPEC, n_frames=80, seed=5)
    det = detect_images(parse_board(SPEC), {n: [im for im, _ in v] for n, v in frames.items()})
    det.corners += np.random.default_rng(0).normal(0, 0.35, det.corners.shape)
    est, rep = calibrate(SPEC, {n: n for n in rig.names}, detections=det)
    err = compare_rigs(est, rig)
    assert err["focal_rel"].max() < 0.003
    assert err["rotation_deg"].max() < 0.1
    assert err["centre_mm"].max() < 3.0
    assert 0.4 < rep.rms_px < 0.6


# ---- issue 19: distortion models, diagnostics, worlds, sparse overlaps --------------------------


def _first_cameras_every_other_frame(det: Detections, n_cams: int) -> Detections:
    """``det`` restricted to its first ``n_cams`` cameras and every second frame."""
    import dataclasses

    c, f = slice(0, n_cams), slice(0, None, 2)
    return dataclasses.replace(
        det,
        names=det.names[c],
        sizes=det.sizes[c],
        frames=det.frames[f],
        corners=det.corners[c, f],
        searched=np.asarray(det.searched)[c],
        partial=np.asarray(det.partial)[c],
        method=np.asarray(det.method)[c, f],
        sharpness=np.asarray(det.sharpness)[c, f],
        rejected=[],
    )


# 3 cameras × 20 frames: the rational model's bundle adjustment on all 4 cameras × 40 frames
# converges slowly (k4-k6 nearly cancel k1-k3: 206 s on a loaded 2-core box, 108 s with 4 cameras ×
# 20 frames, 7 s with 3 × 20). k4-k6 dropped to 0 fails the check (measured); k4-k6 held at
# cv2.calibrateCamera's values in the bundle adjustment would not (the adjustment barely moves them)
@pytest.mark.parametrize("model, n_dist", [("k1k2", 5), ("rational", 8)])
def test_distortion_models_are_refined_whole(small, model, n_dist):
    rig, _, det = small
    det = _first_cameras_every_other_frame(det, 3)
    est, rep = calibrate(SPEC, {n: n for n in det.names}, detections=det, distortion=model)
    assert rep.distortion == model and all(c.dist.size == n_dist for c in est)
    if model == "k1k2":
        assert all(c.dist[4] == 0 for c in est)  # k3 held at 0
    else:  # the bundle adjustment moves k4-k6 (it used to drop them)
        assert all(np.any(c.dist[5:] != 0) for c in est)
    err = compare_rigs(est, rig.subset(det.names))
    assert err["focal_rel"].max() < 0.005 and rep.rms_px < 0.6


def test_view_rms_and_outlier_view_dropped_with_reason(small):
    rig, _, det = small
    corners = det.corners.copy()
    both = np.where(det.seen.sum(0) >= 3)[0]
    f = int(both[len(both) // 2])
    c = int(np.where(det.seen[:, f])[0][0])
    corners[c, f] += 2.5  # one camera's view of a frame others also see: 3.5 px off
    bad = Detections(det.names, det.sizes, det.frames, corners, det.searched, det.partial)
    est, rep = calibrate(SPEC, {n: n for n in rig.names}, detections=bad, fit_intrinsics=False)
    dropped = rep.cameras[c].dropped_views
    assert [d["frame"] for d in dropped] == [f] and "bundle adjustment" in dropped[0]["reason"]
    assert f not in rep.cameras[c].view_rms_px
    assert all(max(r.view_rms_px.values()) < 1.5 for r in rep.cameras)
    assert compare_rigs(est, rig)["rotation_deg"].max() < 0.5  # intrinsics held at calibrateCamera's


def test_high_rms_is_an_error_unless_accepted(small):
    rig, _, det = small
    noisy = Detections(
        det.names,
        det.sizes,
        det.frames,
        det.corners + np.random.default_rng(1).normal(0, 1.6, det.corners.shape),
        det.searched,
        det.partial,
    )
    with pytest.raises(InputError, match=r"camera RMS above 1.5 px \(cam01 .*--accept-high-rms"):
        calibrate(SPEC, {n: n for n in rig.names}, detections=noisy, intrinsics_only=True)
    _, rep = calibrate(
        SPEC, {n: n for n in rig.names}, detections=noisy, intrinsics_only=True, accept_high_rms=True
    )
    assert rep.high_rms == rig.names


def test_world_from_a_named_camera_and_first_frame_seen_by_n(small):
    rig, _, det = small
    est, rep = calibrate(
        SPEC, {n: n for n in rig.names}, detections=det, world="camera:cam03", fit_intrinsics=False
    )
    np.testing.assert_allclose(est["cam03"].R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(est["cam03"].t, 0, atol=1e-9)
    assert rep.world == "camera:cam03"
    est, rep = calibrate(
        SPEC, {n: n for n in rig.names}, detections=det, world="board-seen-by:3", fit_intrinsics=False
    )
    first = int(det.frames[np.where(det.seen.sum(0) >= 3)[0][0]])
    assert rep.world_frame == first
    for bad in ("board-seen-by:0", "camera:nope", "floor"):
        with pytest.raises(InputError, match="world"):
            calibrate(SPEC, {n: n for n in rig.names}, detections=det, world=bad)


def test_cameras_seeing_the_board_only_in_pairs_at_different_times(small):
    """cam01+cam02 see the board in the first third, cam02+cam03 in the second, cam03+cam04 in
    the last: never more than two at once, never cam01 with cam04."""
    rig, _, det = small
    corners = det.corners.copy()
    F = corners.shape[1]
    thirds = np.array_split(np.arange(F), 3)
    keep = np.zeros(corners.shape[:2], bool)
    for k, fr in enumerate(thirds):
        keep[k : k + 2, fr] = True
    corners[~keep] = np.nan
    pairs = Detections(det.names, det.sizes, det.frames, corners, det.searched, det.partial)
    assert (pairs.seen.sum(0) <= 2).all() and not (pairs.seen[0] & pairs.seen[3]).any()
    est, rep = calibrate(SPEC, {n: n for n in rig.names}, detections=pairs)
    err = compare_rigs(est, rig)
    assert err["rotation_deg"].max() < 0.5 and err["centre_mm"].max() < 8.0 and abs(err["scale"] - 1) < 0.005
    assert rep.rms_px < 0.6


def test_intrinsics_restart_escapes_opencvs_focal_length_trap():
    """A strongly distorted wide lens seen to the image corners: OpenCV's homography start lands
    in a local minimum (a focal length ~1.3–3x too long, ~1–3 px RMS); the fit from other
    starting focal lengths recovers the lens. The camera is the demo's seed-1 cam01, which failed so."""
    from calib.intrinsics import _calibrate_once, select_views
    from calib.synthetic import board_trajectory
    from mvbench.camera import Camera

    cam = Camera(
        "cam01",
        (1920, 1080),
        [[1113.857, 0.0, 946.540], [0.0, 1111.009, 541.238], [0.0, 0.0, 1.0]],
        [-0.28665, 0.066930, 0.00094589, -0.00082442, -0.011036],
        [2.5084009, -0.4118868, 0.1452111],
        [35.35, -18.945, 1640.58],
    )
    board = parse_board("charuco:7x5:109:87.2:DICT_6X6_250")
    R_wb, t_wb = board_trajectory(board, 40, seed=1001, extent_mm=(1400.0, 900.0))
    world = board.object_points @ np.swapaxes(R_wb, 1, 2) + t_wb[:, None]
    px = cam.project(world)
    xc = world @ cam.R.T + cam.t
    w, h = cam.size
    ok = (xc[..., 2] > 0) & (px[..., 0] >= 0) & (px[..., 0] < w) & (px[..., 1] >= 0) & (px[..., 1] < h)
    # only where the distortion polynomial is still one-to-one (beyond it no real lens images a corner)
    ok &= np.linalg.norm(cam.undistort(px) - xc[..., :2] / xc[..., 2:3], axis=-1) < 1e-6
    rng = np.random.default_rng(0)
    corners = np.where(ok[..., None], px + rng.normal(0.0, 0.1, px.shape), np.nan)[ok.sum(1) >= 6]
    views = select_views(board.object_points, corners, cam.size, 40)
    K, dist, rms, _ = _calibrate_once(board.object_points, corners, cam.size, views, "k3")
    assert rms < 0.3
    np.testing.assert_allclose(np.diag(K)[:2], np.diag(cam.K)[:2], rtol=0.01)
    np.testing.assert_allclose(K[:2, 2], cam.K[:2, 2], atol=8.0)
