"""Boards as printed and filmed (issue 30): an inverted print, a camera under the board seeing it from
behind, cameras mounted in portrait and upside down, a video with rotation metadata, the dictionary
named when the spec's finds nothing, image corners the board never reached, the lens across the field,
and the same footage given for two cameras — from the project's own board renderer."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from calib import calibrate, compare_rigs, parse_board
from calib.detect import detect_images
from calib.synthetic import render_board_images, ring_rig
from mvbench.cli import main
from mvbench.errors import InputError

SPEC = "charuco:9x6:70:52:DICT_6X6_250"


@pytest.fixture(scope="module")
def filmed():
    """4 cameras at 960x540 (cam02 in portrait, cam03 under the mat looking up at the board's back,
    cam04 upside down), 40 frames of an inverted print: truth, frames, detections."""
    rig = ring_rig(4, size=(960, 540), seed=1, roll_deg=(0, 90, 0, 180), below=(2,))
    frames = render_board_images(rig, SPEC, n_frames=40, seed=0, inverted=True)
    det = detect_images(parse_board(SPEC), {n: [im for im, _ in v] for n, v in frames.items()})
    return rig, frames, det


def test_inverted_mirrored_and_turned_boards_are_found_where_they_are(filmed):
    rig, frames, det = filmed
    assert rig["cam02"].size == (540, 960) and det.sizes[1] == (540, 960)
    truth = np.stack([[gt for _, gt in frames[n]] for n in rig.names])  # [C, F, N, 2]
    both = np.isfinite(det.corners[..., 0]) & np.isfinite(truth[..., 0])
    for c, name in enumerate(rig.names):
        err = det.corners[c][both[c]] - truth[c][both[c]]
        assert both[c].sum() > 300, name
        # every id on its own corner, as accurate as a normal print of this rig (0.13-0.36 px RMS)
        assert (
            np.sqrt(np.mean(np.sum(err**2, -1))) < 0.45 and np.median(np.linalg.norm(err, axis=-1)) < 0.16
        ), name
        # the board is found wherever it is well in view (not at a grazing angle: squares ≳ 15 px)
        good = (np.isfinite(truth[c, ..., 0]).sum(-1) >= 20) & (
            np.nan_to_num(np.ptp(truth[c], axis=1)).min(-1) > 100
        )
        assert good.sum() >= 5 and det.seen[c][good].mean() >= 0.85, name
    methods = {n: set(det.method_counts(c)) for c, n in enumerate(rig.names)}
    assert methods["cam03"] == {"charuco-inverted-mirrored"}  # from behind, through the sheet
    assert all(m == {"charuco-inverted"} for n, m in methods.items() if n != "cam03")


def test_the_rig_as_filmed_calibrates_to_the_usual_targets(filmed):
    rig, _, det = filmed
    est, rep = calibrate(SPEC, {n: n for n in rig.names}, detections=det)
    err = compare_rigs(est, rig)
    assert err["focal_rel"].max() < 0.003
    assert err["rotation_deg"].max() < 0.3  # 4 cameras x 40 frames at 960x540, as test_calib's small rig
    assert err["centre_mm"].max() < 3.0
    assert rep.rms_px < 0.6
    # the lens across the field: residuals per 3 x 3 image region, each well under a pixel
    for c in rep.cameras:
        vals = [v for row in c.region_rms_px for v in row if v is not None]
        assert len(vals) >= 4 and max(vals) < 1.0
        assert sum(map(sum, c.region_points)) == c.observations
        assert 0 < c.covered_area <= 1


def test_checkerboard_printed_inverted_reads_as_turned_half_a_turn():
    """A checkerboard whose colours are inverted is the same pattern turned 180° in its plane: found,
    with the corner ids of that turn (same grid, so intrinsics and extrinsics are unchanged)."""
    board = parse_board("checkerboard:6x5:80")
    rig = ring_rig(1, size=(640, 360), seed=2)
    frames = render_board_images(rig, board, n_frames=10, seed=4, max_tilt_deg=30)["cam01"]
    hits = 0
    for im, _ in frames:
        a, b = board.detect_frame(im), board.detect_frame(255 - im)
        if np.isfinite(a.corners[:, 0]).all() and np.isfinite(b.corners[:, 0]).all():
            np.testing.assert_allclose(b.corners, a.corners[::-1], atol=0.3)
            hits += 1
    assert hits >= 3


def _checkerboard_as_detected(rig, board, n_frames, seed=0, noise_px=0.2):
    """Detections of a checkerboard as the detector labels them, without rendering: the true corners,
    in the labelling of the board's other side where a camera sees its back (one image cannot tell a
    back view from the front of the board flipped over, and the detector reads it so)."""
    from calib.detect import Detections
    from calib.synthetic import board_trajectory

    R_wb, t_wb = board_trajectory(board, n_frames, seed=seed, max_tilt_deg=30)
    world = np.einsum("fij,nj->fni", R_wb, board.object_points) + t_wb[:, None]
    rng = np.random.default_rng(seed)
    corners = []
    for cam in rig:
        px = cam.project(world) + rng.normal(0, noise_px, world.shape[:2] + (2,))
        w, h = cam.size
        inside = ((px >= 0) & (px <= [w - 1, h - 1])).all(-1).all(-1) & (
            cam.world_to_camera(world)[..., 2] > 0
        ).all(-1)
        z_cb = np.einsum("ij,fj->fi", cam.R, R_wb[:, :, 2])  # the board's z (into the print) in the camera
        back = np.einsum("fi,fi->f", z_cb, np.einsum("ij,fj->fi", cam.R, t_wb) + cam.t) < 0
        px = np.where(back[:, None, None], board.other_side(px), px)
        corners.append(np.where(inside[:, None, None], px, np.nan))
    C, F = len(rig), n_frames
    return Detections(
        rig.names, [c.size for c in rig], np.arange(F), np.stack(corners), np.full(C, F), np.zeros(C, int)
    )


def test_checkerboard_seen_from_behind_is_told_by_the_other_cameras():
    """A checkerboard's back looks like its front flipped over: one image cannot tell them apart, but
    the camera's pose relative to the others only stays put from frame to frame with the right one."""
    board = parse_board("checkerboard:7x4:80")
    rig = ring_rig(4, size=(960, 540), seed=1, below=(2,))
    det = _checkerboard_as_detected(rig, board, 40)
    est, rep = calibrate(board, {n: n for n in rig.names}, detections=det)
    assert [c.from_behind_views > 0 for c in rep.cameras] == [False, False, True, False]
    err = compare_rigs(est, rig)
    assert err["focal_rel"].max() < 0.003 and err["rotation_deg"].max() < 0.3 and err["centre_mm"].max() < 3.0


@pytest.mark.slow
def test_rendered_checkerboard_seen_from_behind_calibrates():
    """The same from rendered footage: the detector's labelling of a back view is the other side's."""
    spec = "checkerboard:7x4:80"
    rig = ring_rig(4, size=(960, 540), seed=1, below=(2,))
    frames = render_board_images(rig, spec, n_frames=40, seed=0, max_tilt_deg=40)
    det = detect_images(parse_board(spec), {n: [im for im, _ in v] for n, v in frames.items()})
    est, rep = calibrate(spec, {n: n for n in rig.names}, detections=det)
    assert [c.from_behind_views > 0 for c in rep.cameras] == [False, False, True, False]
    err = compare_rigs(est, rig)
    assert err["focal_rel"].max() < 0.003 and err["rotation_deg"].max() < 0.3 and err["centre_mm"].max() < 3.0


def _write_rotated_video(path, frames, degrees):
    """Frames as shown (portrait), stored turned back with display-rotation metadata, as phones do."""
    import av

    turn = {90: cv2.ROTATE_90_CLOCKWISE, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}[degrees]
    stored = [cv2.rotate(f, turn) for f in frames]
    h, w = stored[0].shape
    with av.open(str(path), "w") as out:
        st = out.add_stream("libx264", rate=10)
        st.width, st.height, st.pix_fmt = w, h, "yuv420p"
        st.options = {"crf": "0"}
        st.set_display_rotation(degrees)
        for f in stored:
            for pkt in st.encode(
                av.VideoFrame.from_ndarray(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR), format="bgr24")
            ):
                out.mux(pkt)
        for pkt in st.encode():
            out.mux(pkt)


def test_video_with_rotation_metadata_is_read_as_shown(tmp_path):
    from calib import FrameSource

    rig = ring_rig(1, size=(640, 360), seed=5, roll_deg=(90,))
    frames = render_board_images(rig, SPEC, n_frames=6, seed=3)["cam01"]
    shown = [im for im, _ in frames]
    _write_rotated_video(tmp_path / "phone.mp4", shown, 90)
    src = FrameSource(tmp_path / "phone.mp4")
    assert src.size == (360, 640) and src.rotation_deg in (90, 270)
    read = [g for _, g in src.read(range(6))]
    board = parse_board(SPEC)
    found = 0
    for g, (im, gt) in zip(read, frames):
        assert g.shape == im.shape and np.abs(g.astype(float) - im).mean() < 3  # the same image, turned back
        res, ref = board.detect_frame(g), board.detect_frame(im)
        ok = np.isfinite(res.corners[:, 0]) & np.isfinite(gt[:, 0]) & np.isfinite(ref.corners[:, 0])
        if ok.sum() > 10:
            found += 1
            assert (
                np.sqrt(np.mean(np.sum((res.corners[ok] - gt[ok]) ** 2, -1))) < 1.0
            )  # the render's own noise
            assert (
                np.median(np.linalg.norm(res.corners[ok] - ref.corners[ok], axis=-1)) < 0.05
            )  # what was filmed
    assert found >= 2


def _image_folders(tmp_path, frames, names=None):
    out = {}
    for name, v in frames.items():
        d = tmp_path / (names or {}).get(name, name)
        d.mkdir()
        for k, (im, _) in enumerate(v):
            cv2.imwrite(str(d / f"{k:03d}.png"), im)
        out[name] = str(d)
    return out


def test_nothing_found_names_the_dictionary_the_footage_shows(tmp_path):
    rig = ring_rig(2, size=(640, 360), seed=1)
    frames = render_board_images(rig, "charuco:9x6:70:52:DICT_4X4_50", n_frames=6, seed=0)
    sources = _image_folders(tmp_path, frames)
    with pytest.raises(
        InputError,
        match=r"the footage shows DICT_4X4_50 markers .* not the board spec's DICT_6X6_250; with it "
        r"the board is found in \d of 3 frames: try --board "
        r"charuco:9x6:70:52:DICT_4X4_50",
    ):
        calibrate(SPEC, sources)


def test_calibrate_cli_warns_of_unreached_corners_and_draws_the_lens_regions(tmp_path, capsys):
    rig = ring_rig(2, size=(640, 360), seed=3)
    frames = render_board_images(
        rig, SPEC, n_frames=16, seed=1, extent_mm=(80.0, 60.0), height_mm=(0.0, 100.0)
    )
    sources = _image_folders(tmp_path, frames)
    out = tmp_path / "cal" / "calibration.toml"
    code = main(
        [
            "calibrate",
            "--board",
            SPEC,
            *[f"--camera={n}={p}" for n, p in sources.items()],
            "--out",
            str(out),
            "--accept-high-rms",
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert (
        "warning: camera cam01: the board never reached the image's" in printed and "extrapolated" in printed
    )
    import json

    rep = json.loads((out.parent / "calibration_report.json").read_text())
    assert rep["cameras"][0]["corners_missed"] and len(rep["cameras"][0]["region_rms_px"]) == 3
    assert (out.parent / "lens_regions.png").stat().st_size > 5000


def test_the_same_footage_for_two_cameras_is_refused(tmp_path, capsys):
    rig = ring_rig(2, size=(640, 360), seed=3)
    frames = render_board_images(rig, SPEC, n_frames=12, seed=1)
    sources = _image_folders(tmp_path, frames)
    code = main(
        [
            "calibrate",
            "--board",
            SPEC,
            f"--camera=a={sources['cam01']}",
            f"--camera=b={sources['cam01']}",
            "--out",
            str(tmp_path / "x.toml"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cameras a and b are given the same footage" in err[0]
    shutil.copytree(sources["cam01"], tmp_path / "copy")  # the same video under another name
    code = main(
        [
            "calibrate",
            "--board",
            SPEC,
            f"--camera=a={sources['cam01']}",
            f"--camera=b={tmp_path / 'copy'}",
            f"--camera=c={sources['cam02']}",
            "--out",
            str(tmp_path / "y.toml"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cameras a and b coincide" in err[0]
    assert not (tmp_path / "y.toml").exists()


@pytest.mark.parametrize("px_per_mm", [0.525, 0.8, 1.075, 1.35])
def test_board_renders_where_opencv_asserts(px_per_mm):
    """OpenCV's generateImage asserts for some square sizes (7x5, 109/87.2 mm at 57, 87, 117, 147 px a
    square: the demo's board videos crashed for 10 of 16 seeds); the renderer takes the nearest size
    that renders, its matrix says which, and the board is found in the image at the corners it gives."""
    import cv2

    from calib import parse_board

    board = parse_board("charuco:7x5:109:87.2:DICT_6X6_250")
    img, M = board.render(px_per_mm)
    sq_px = M[0, 0] * board.square_mm
    assert abs(sq_px - board.square_mm * px_per_mm) <= 4 and float(sq_px).is_integer()
    assert img.shape == (board.rows * sq_px + 2 * (sq_px // 2), board.cols * sq_px + 2 * (sq_px // 2))
    det = cv2.aruco.CharucoDetector(board._make_board())
    corners, ids, _, _ = det.detectBoard(img)
    assert ids is not None and len(ids) == (board.cols - 1) * (board.rows - 1)
    obj = board.object_points[ids.ravel()]
    want = obj[:, :2] * M[0, 0] + M[:2, 2]
    np.testing.assert_allclose(corners.reshape(-1, 2), want, atol=0.6)
