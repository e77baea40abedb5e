"""Board specs, frame sources, checkerboards and the ``mvbench calibrate`` command (issue 4)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib import CharucoBoard, Checkerboard, FrameSource, parse_board
from calib.detect import detect_all
from calib.frames import sample_indices
from calib.synthetic import BoardRendering, VideoEncoding, render_board_images, render_board_videos, ring_rig
from mvbench import read_rig
from mvbench.cli import main
from mvbench.errors import InputError

SPEC = "charuco:9x6:70:52:DICT_6X6_250"


def test_parse_specs():
    b = parse_board("charuco:7x5:109:87.2:DICT_6X6_250")
    assert isinstance(b, CharucoBoard) and (b.cols, b.rows, b.square_mm, b.marker_mm) == (7, 5, 109, 87.2)
    assert b.n_corners == 6 * 4 and not b.legacy
    np.testing.assert_allclose(b.object_points[0], [109, 109, 0])
    assert parse_board("charuco:7x6:50:37:DICT_4X4_50:legacy").legacy
    c = parse_board("checkerboard:4x7:60")
    assert isinstance(c, Checkerboard) and c.n_corners == 28
    np.testing.assert_allclose(c.object_points[[0, 1, 4]], [[60, 60, 0], [120, 60, 0], [60, 120, 0]])
    for bad in (
        "charuco:7x5:109:87.2",
        "charuco:7x5:50:60:DICT_6X6_250",
        "charuco:7x5:50:30:DICT_NOPE",
        "checkerboard:4-7:60",
        "checkerboard:4x7:-1",
        "hexboard:3x3:1",
        "charuco:7x5:50:30:DICT_6X6_250:old",
    ):
        with pytest.raises(InputError):
            parse_board(bad)


def test_sample_indices_spread():
    np.testing.assert_array_equal(sample_indices(5, None), np.arange(5))
    idx = sample_indices(300, 10)
    assert len(idx) == 10 and idx[0] == 0 and idx[-1] == 299 and np.all(np.diff(idx) >= 30)


def test_checkerboard_detection_order_and_accuracy():
    spec = "checkerboard:6x5:60"
    rig = ring_rig(3, size=(960, 540), seed=2)
    frames = render_board_images(rig, spec, n_frames=12, seed=1)
    board = parse_board(spec)
    n_found, errs = 0, []
    for name in rig.names:
        for img, truth in frames[name]:
            corners, _ = board.detect(img)
            if np.isfinite(corners).all():
                n_found += 1
                errs.append(np.abs(corners - truth).max())
    assert n_found >= 10
    assert max(errs) < 1.5  # every accepted detection in the right order (a wrong order is off by squares)
    assert np.median(errs) < 0.5


def test_image_folder_and_glob_sources(tmp_path):
    rig = ring_rig(1, size=(640, 360), seed=0)
    frames = render_board_images(rig, SPEC, n_frames=6, seed=0)
    folder = tmp_path / "cam01"
    folder.mkdir()
    for i, (img, _) in enumerate(frames["cam01"]):
        cv2.imwrite(str(folder / f"{i:03d}.png"), img)
    src = FrameSource(folder)
    assert src.n_frames == 6 and src.size == (640, 360)
    got = dict(src.read([4, 1]))
    np.testing.assert_array_equal(got[4], frames["cam01"][4][0])
    assert FrameSource(str(folder / "*.png")).n_frames == 6
    with pytest.raises(InputError, match="no images"):
        FrameSource(tmp_path / "empty*.png")


def test_video_detection_parallel_equals_sequential(tmp_path):
    rig = ring_rig(2, size=(640, 360), seed=0)
    paths = render_board_videos(rig, SPEC, tmp_path, BoardRendering(n_frames=20), seed=0)
    board = parse_board(SPEC)
    sources = {n: FrameSource(p) for n, p in paths.items()}
    assert all(s.n_frames == 20 and s.size == (640, 360) for s in sources.values())
    par = detect_all(board, sources, max_frames=12, workers=2, chunk=5)
    seq = detect_all(board, sources, max_frames=12, workers=1)
    assert len(par.frames) == 12 and (par.searched == 12).all()
    np.testing.assert_array_equal(par.corners, seq.corners)
    assert par.seen.sum() > 6


def test_board_video_bitrate_and_key_frame_interval_reach_the_encoder(tmp_path):
    rig = ring_rig(1, size=(640, 360), seed=0)
    twelve = BoardRendering(n_frames=12)
    default = render_board_videos(rig, SPEC, tmp_path / "default", twelve, seed=0)["cam01"]
    low = render_board_videos(
        rig, SPEC, tmp_path / "low", twelve, VideoEncoding(bitrate=200_000, gop=12), seed=0
    )["cam01"]
    assert low.stat().st_size < 0.75 * default.stat().st_size
    images = render_board_images(rig, SPEC, n_frames=12, seed=0)["cam01"]
    for path, tol in ((default, 3.0), (low, 8.0)):  # mean |grey error| of the decoded frames
        src = FrameSource(path)
        assert src.n_frames == 12 and src.size == (640, 360)
        got = dict(src.read([0, 11]))
        assert all(np.mean(np.abs(got[f].astype(float) - images[f][0])) < tol for f in (0, 11))


def test_board_rendering_and_encoding_settings_reach_the_renderer_and_the_encoder(tmp_path):
    from calib.synthetic import RingLayout

    rig = ring_rig(1, size=(640, 360), seed=0, layout=RingLayout(focal_px=500.0, dist=(0.0,) * 5))
    assert abs(rig[0].K[0, 0] / 500.0 - 1) <= 0.05 and not rig[0].dist.any()
    rendering = BoardRendering(n_frames=6, inverted=True, trajectory={"max_tilt_deg": 20.0})
    path = render_board_videos(rig, SPEC, tmp_path, rendering, VideoEncoding(fps=15), seed=3)["cam01"]
    images = render_board_images(rig, SPEC, n_frames=6, seed=3, inverted=True, max_tilt_deg=20.0, fps=15)[
        "cam01"
    ]
    cap = cv2.VideoCapture(str(path))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(15.0, rel=1e-3)
    cap.release()
    src = FrameSource(path)
    got = dict(src.read([0, 5]))
    assert src.n_frames == 6 and all(
        np.mean(np.abs(got[f].astype(float) - images[f][0])) < 3.0 for f in (0, 5)
    )


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    out = tmp_path_factory.mktemp("calib_videos")
    rig = ring_rig(3, size=(800, 450), seed=4)
    paths = render_board_videos(rig, SPEC, out, BoardRendering(n_frames=36), seed=2)
    return rig, paths, out


def test_cli_calibrate_writes_rig_and_report(videos, tmp_path):
    rig, paths, _ = videos
    out, rep = tmp_path / "calibration.toml", tmp_path / "report.json"
    args = ["calibrate", "--board", SPEC, "--out", str(out), "--report", str(rep)]
    for n, p in paths.items():
        args += ["--camera", f"{n}={p}"]
    assert main(args) == 0
    est = read_rig(out)
    assert est.names == rig.names and est.metadata["error"] < 0.6
    focal = np.array([e.K[0, 0] / t.K[0, 0] - 1 for e, t in zip(est, rig)])
    assert np.abs(focal).max() < 0.01
    import json

    report = json.loads(rep.read_text())
    assert [c["name"] for c in report["cameras"]] == rig.names
    assert all(c["frames_searched"] == 36 and c["detections"] > 10 for c in report["cameras"])
    # issue 19: per-view RMS, detectors and the figures beside the report
    assert all(c["detectors"] == {"charuco": c["detections"]} for c in report["cameras"])
    assert all(len(c["view_rms_px"]) > 10 and max(c["view_rms_px"].values()) < 1.5 for c in report["cameras"])
    n_views = min(c["detections"] for c in report["cameras"])
    assert report["distortion"] == ("k3" if n_views >= 12 else "k1k2") and report["pattern"] == "new"
    for fig in ("coverage.png", "residuals.png", "rig.png"):
        assert (tmp_path / fig).read_bytes()[:4] == b"\x89PNG"


def test_cli_bad_inputs_exit_2_without_output(videos, tmp_path, capsys):
    rig, paths, folder = videos
    out = tmp_path / "calibration.toml"
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video at all" * 100)
    blank = tmp_path / "blank.mp4"
    w = cv2.VideoWriter(str(blank), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (320, 240), isColor=False)
    for _ in range(36):
        w.write(np.full((240, 320), 128, np.uint8))
    w.release()
    good = [f"--camera={n}={p}" for n, p in paths.items()]
    cases = [
        ([f"--camera=camX={broken}"], r"camera camX: unreadable video"),
        (good + [f"--camera=camZ={blank}"], r"camera camZ: no board found in 36 frames searched"),
    ]
    for cams, message in cases[:2]:
        code = main(["calibrate", "--board", SPEC, "--out", str(out), *cams])
        err = capsys.readouterr().err
        assert code == 2, err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert __import__("re").search(message, err), err
        assert not out.exists()
    code = main(["calibrate", "--board", "charuco:9x6:70:52:DICT_4X4_50", "--out", str(out), *good])
    err = capsys.readouterr().err
    assert code == 2 and "no board found" in err and "board spec" in err and not out.exists()
    code = main(["calibrate", "--board", "charuco:9x6:70", "--out", str(out), *good])
    assert code == 2 and not out.exists()
