"""``mvbench overlay``: detections, reprojected reference and residual lines, tiled per frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvbench.overlay import BAD_PX, GOOD_PX, draw_camera, residual_bgr, tile
from test_triangulation import make_rig, run_cli, write_session
from test_video import read_frames


def test_residual_colours_run_green_to_red():
    c = residual_bgr(np.array([0.0, GOOD_PX, (GOOD_PX + BAD_PX) / 2, BAD_PX, 100.0]))
    np.testing.assert_array_equal(c[0], [0, 255, 0])
    np.testing.assert_array_equal(c[2], [0, 255, 255])  # yellow half-way
    np.testing.assert_array_equal(c[3], [0, 0, 255])
    np.testing.assert_array_equal(c[4], [0, 0, 255])


def test_draw_camera_marks_detection_reprojection_and_a_red_residual():
    img = np.zeros((400, 600, 3), np.uint8)
    det = np.array([[100.0, 100.0, 0.9], [300.0, 200.0, 0.9], [50.0, 50.0, 0.1]])
    rep = np.array([[100.0, 101.0], [340.0, 200.0], [np.nan, np.nan]])
    draw_camera(img, det, rep, label="")
    assert tuple(img[200, 320]) == (0, 0, 255)  # the 40-px residual line is red mid-way
    assert tuple(img[101, 100]) == (255, 255, 255)  # the reprojected reference dot
    assert tuple(img[95, 100]) == (255, 200, 0)  # the detection's ring (radius 5)
    assert not img[45:56, 45:56].any()  # below the gate: not drawn


def test_tile_grid():
    ims = [np.full((108, 192, 3), i, np.uint8) for i in range(5)]
    t = tile(ims, tile_width=96)
    assert t.shape == (2 * 54, 3 * 96, 3)  # 5 images: ⌈√5⌉ = 3 columns, 2 rows
    assert t[0, 0, 0] == 0 and t[0, 96, 0] == 1 and t[54, 96, 0] == 4 and not t[54, 192:].any()


def test_cli_overlay_writes_one_tiled_png_per_frame(tmp_path, capsys):
    rig = make_rig(4, seed=50, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(51).normal(0, 300, (6, 17, 3))
    sess = write_session(tmp_path, rig, X)
    out = tmp_path / "ov"
    assert run_cli(["overlay", str(sess / "rec01"), "--source", "sapiens", "--frames", "0,10", "--out", str(out),
                    "--tile-width", "320"]) == 0
    pngs = sorted(out.glob("*.png"))
    assert [p.name for p in pngs] == ["infant01_s1_rec01_frame0.png", "infant01_s1_rec01_frame10.png"]
    img = cv2.imread(str(pngs[0]))
    w, h = rig.cameras[0].size
    assert img.shape == (2 * round(320 * h / w), 2 * 320, 3)
    # noise-free detections: every residual is green, none red
    assert np.count_nonzero((img[..., 2] > 200) & (img[..., 1] < 60) & (img[..., 0] < 60)) == 0
    assert "triangulated now" in capsys.readouterr().out
    assert run_cli(["overlay", str(sess / "rec01"), "--source", "sapiens", "--frames", "3", "--out", str(out)]) == 2
    assert "frame(s) 3 not in the sapiens keypoints" in capsys.readouterr().err
    # with a stored triangulation and a model spec: the same detections drawn on the same reference
    assert run_cli(["triangulate", str(sess / "rec01"), "--source", "sapiens"]) == 0
    capsys.readouterr()
    out2 = tmp_path / "ov2"
    assert run_cli(["overlay", str(sess / "rec01"), "--source", "sapiens", "--model", "keypoints:sapiens",
                    "--frames", "0", "--out", str(out2), "--tile-width", "320"]) == 0
    assert "reference: sapiens.npz (robust published" in capsys.readouterr().out
    np.testing.assert_array_equal(cv2.imread(str(out2 / pngs[0].name)), img)


def test_frames_accepts_ranges():
    from mvbench.cli.overlay import _frames
    from mvbench.errors import InputError

    assert _frames("0,10,3-6,4") == [0, 10, 3, 4, 5, 6]
    for bad in ("5-2", "-3", "a", "1-", ""):
        with pytest.raises(InputError):
            _frames(bad)


def test_cli_overlay_mp4_holds_the_png_frames(tmp_path, capsys):
    rig = make_rig(4, seed=52, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(53).normal(0, 300, (8, 17, 3))
    sess = write_session(tmp_path, rig, X)
    png_dir, mp4_dir = tmp_path / "png", tmp_path / "mp4"
    args = ["overlay", str(sess / "rec01"), "--source", "sapiens", "--tile-width", "322"]
    frames = "10,15,20,25"  # the session's frames are multiples of 5
    assert run_cli(args + ["--frames", frames, "--out", str(png_dir)]) == 0
    assert run_cli(args + ["--frames", frames, "--out", str(mp4_dir), "--mp4", "--fps", "5"]) == 0
    assert "4 frames at 5 fps" in capsys.readouterr().out
    (video,) = list(mp4_dir.iterdir())  # only the video, no temporary left beside it
    assert video.name == "infant01_s1_rec01_frames10-25.mp4"
    frames = read_frames(video)
    assert len(frames) == 4
    for f, img in zip(range(10, 30, 5), frames):
        png = cv2.imread(str(png_dir / f"infant01_s1_rec01_frame{f}.png"))
        h, w = png.shape[:2]
        assert img.shape[0] == h + h % 2 and img.shape[1] == w + w % 2
        err = np.abs(img[:h, :w].astype(np.int16) - png.astype(np.int16)).max(-1)
        drawn = png.max(-1) > 100  # the marks and lines (the canvas is black)
        assert drawn.sum() > 200 and err[drawn].mean() < 60  # lossy codec, but the same marks where drawn
