"""``mvbench overlay``: detections, reprojected reference and residual lines, tiled per frame."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from mvbench.overlay import (
    BAD_PX,
    CAPTION_BOX_BGR,
    DETECTION_BGR,
    GOOD_PX,
    OTHER_BGR,
    REFERENCE_BGR,
    caption,
    draw_camera,
    legend,
    residual_bgr,
    tile,
)

from helpers import make_rig, read_frames, run_cli, write_session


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


def test_bones_join_keypoints_and_markers_keep_their_size_on_the_tile():
    det = np.array([[100.0, 100.0, 0.9], [300.0, 100.0, 0.9], [300.0, 300.0, 0.1]])
    rep = np.full((3, 2), np.nan)
    img = draw_camera(np.zeros((400, 600, 3), np.uint8), det, rep, bones=np.array([[0, 1], [1, 2]]))
    assert tuple(img[100, 200]) == DETECTION_BGR  # the bone 0-1, half-way
    assert not img[200, 300].any()  # 1-2: keypoint 2 is below the gate, no bone
    big = draw_camera(np.zeros((800, 1200, 3), np.uint8), det * [2, 2, 1], rep, scale=2.0)
    assert tuple(img[95, 100]) == DETECTION_BGR and tuple(big[190, 200]) == DETECTION_BGR  # radius 5, 10
    small = cv2.resize(big, (600, 400), interpolation=cv2.INTER_AREA)
    assert small[95, 100].max() > 150  # the ring is where the 1× ring is, once shrunk
    # another person: magenta crosses and bones, not in the subject's colour
    other = draw_camera(
        np.zeros((400, 600, 3), np.uint8),
        np.full((3, 3), np.nan),
        rep,
        others=det[None] + [0, 50, 0],
        bones=np.array([[0, 1]]),
    )
    assert tuple(other[150, 200]) == OTHER_BGR and not np.all(other == DETECTION_BGR, axis=-1).any()


def test_layout_bones_are_body_keypoints_of_the_layout():
    from mvbench.layouts import get_layout

    for name, n in (("coco17", 16), ("body25", 27), ("goliath308", 25), ("halpe26", 27)):
        lay = get_layout(name)
        assert lay.bone_indices.shape == (n, 2) and lay.bone_indices.max() < len(lay)
        named = {tuple(lay.keypoints[i] for i in b) for b in lay.bone_indices}
        assert ("left_elbow", "left_wrist") in named and ("right_knee", "right_ankle") in named


def test_caption_sits_on_a_backing_box_with_the_agreement_border():
    img = np.full((120, 400, 3), 255, np.uint8)  # a bright video frame
    caption(img, [("cam01", (255, 255, 255)), (" 12.0 px", (0, 255, 255))], (0, 255, 255), font_px=14)
    box = img[6:24, 6:60]
    assert (
        np.all(box == CAPTION_BOX_BGR, axis=-1).mean() > 0.5  # dark behind the white text
        and np.all(box == (255, 255, 255), axis=-1).any()
    )
    assert tuple(img[60, 0]) == (0, 255, 255) and tuple(img[119, 200]) == (0, 255, 255)  # the border
    assert tuple(img[60, 200]) == (255, 255, 255)  # the picture itself is untouched


def test_legend_names_every_mark_and_wraps():
    wide, narrow = legend(1600, "sapiens", others=True), legend(300, "sapiens", others=True)
    assert wide.shape[1] == 1600 and narrow.shape[1] == 300 and narrow.shape[0] > wide.shape[0]
    for strip in (wide, narrow):
        for colour in (DETECTION_BGR, REFERENCE_BGR, OTHER_BGR, (0, 255, 0), (0, 0, 255)):
            assert np.all(strip == colour, axis=-1).any(), colour
    assert not np.all(legend(1600, "sapiens") == OTHER_BGR, axis=-1).any()  # no crosses, no entry


def test_tile_grid():
    ims = [np.full((108, 192, 3), i, np.uint8) for i in range(5)]
    t = tile(ims, tile_width=96)
    assert t.shape == (2 * 54, 3 * 96, 3)  # 5 images: ⌈√5⌉ = 3 columns, 2 rows
    assert t[0, 0, 0] == 0 and t[0, 96, 0] == 1 and t[54, 96, 0] == 4 and not t[54, 192:].any()


def _tiles_height(rig, tile_width, rows=2):
    w, h = rig.cameras[0].size
    return rows * round(tile_width * h / w)


def test_cli_overlay_writes_one_tiled_png_per_frame(tmp_path, capsys):
    rig = make_rig(4, seed=50, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(51).normal(0, 300, (6, 17, 3))
    sess = write_session(tmp_path, rig, X)
    out = tmp_path / "ov"
    assert (
        run_cli(
            [
                "overlay",
                str(sess / "rec01"),
                "--source",
                "sapiens",
                "--frames",
                "0,10",
                "--out",
                str(out),
                "--tile-width",
                "320",
            ]
        )
        == 0
    )
    pngs = sorted(out.glob("*.png"))
    assert [p.name for p in pngs] == ["infant01_s1_rec01_frame0.png", "infant01_s1_rec01_frame10.png"]
    img = cv2.imread(str(pngs[0]))
    th = _tiles_height(rig, 320)
    assert img.shape[1] == 2 * 320 and th + 20 < img.shape[0] < th + 120  # the tiles, then the legend strip
    tiles = img[:th]
    # noise-free detections: every residual is green, none red; each tile's border is its camera's
    # agreement colour (green: a median residual of 0 px)
    assert np.count_nonzero((tiles[..., 2] > 200) & (tiles[..., 1] < 60) & (tiles[..., 0] < 60)) == 0
    for r0, c0 in ((0, 0), (0, 320), (th // 2, 0), (th // 2, 320)):
        assert tuple(tiles[r0 + th // 4, c0]) == (0, 255, 0)
    assert "triangulated now" in capsys.readouterr().out
    assert (
        run_cli(["overlay", str(sess / "rec01"), "--source", "sapiens", "--frames", "3", "--out", str(out)])
        == 2
    )
    assert "frame(s) 3 not in the sapiens keypoints" in capsys.readouterr().err
    # with a stored triangulation and a model spec: the same detections drawn on the same reference
    assert run_cli(["triangulate", str(sess / "rec01"), "--source", "sapiens"]) == 0
    capsys.readouterr()
    out2 = tmp_path / "ov2"
    assert (
        run_cli(
            [
                "overlay",
                str(sess / "rec01"),
                "--source",
                "sapiens",
                "--model",
                "keypoints:sapiens",
                "--frames",
                "0",
                "--out",
                str(out2),
                "--tile-width",
                "320",
            ]
        )
        == 0
    )
    assert "reference: sapiens.npz (robust published" in capsys.readouterr().out
    again = cv2.imread(str(out2 / pngs[0].name))
    np.testing.assert_array_equal(again[:th], tiles)  # the legend names the model instead of the source
    # frames out of order: a model's detections are placed on each frame as evaluate places them
    out3 = tmp_path / "ov3"
    assert (
        run_cli(
            [
                "overlay",
                str(sess / "rec01"),
                "--source",
                "sapiens",
                "--model",
                "keypoints:sapiens",
                "--frames",
                "10,0",
                "--out",
                str(out3),
                "--tile-width",
                "320",
            ]
        )
        == 0
    )
    np.testing.assert_array_equal(cv2.imread(str(out3 / pngs[0].name))[:th], tiles)


def test_cli_overlay_model_that_draws_nothing_is_an_error(tmp_path, capsys):
    """A trc: model is drawn as its projection (it has no 2D confidence); a pattern or source that
    gives nothing is exit 2 naming it and where it looked; an empty camera is a warning."""
    rig = make_rig(4, seed=54, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(55).normal(0, 300, (6, 17, 3))
    sess = write_session(tmp_path, rig, X)
    rec = sess / "rec01"
    assert run_cli(["triangulate", str(rec), "--source", "sapiens"]) == 0
    assert (
        run_cli(
            [
                "export",
                str(rec),
                "--source",
                "sapiens",
                "--format",
                "trc",
                "--out",
                str(rec / "pose-3d" / "tool.trc"),
            ]
        )
        == 0
    )
    capsys.readouterr()
    base = ["overlay", str(rec), "--source", "sapiens", "--frames", "0", "--tile-width", "320"]
    assert run_cli(base + ["--out", str(tmp_path / "a")]) == 0
    assert run_cli(base + ["--out", str(tmp_path / "b"), "--model", "trc:pose-3d/*.trc"]) == 0
    th = _tiles_height(rig, 320)
    a = cv2.imread(str(tmp_path / "a" / "infant01_s1_rec01_frame0.png"))[:th]
    b = cv2.imread(str(tmp_path / "b" / "infant01_s1_rec01_frame0.png"))[:th]
    ring = np.all(a == DETECTION_BGR, axis=-1)
    assert ring.sum() > 100 and np.all(b == DETECTION_BGR, axis=-1)[ring].mean() > 0.95  # the same rings
    capsys.readouterr()
    for spec, said in (("trc:pose-3d/*.c3d", "pose-3d/*.c3d"), ("keypoints:nosuch", "keypoints/nosuch")):
        assert run_cli(base + ["--out", str(tmp_path / "c"), "--model", spec]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert (
            line.startswith(f"mvbench: error: --model {spec} draws nothing in infant01/s1/rec01")
            and said in line
        )
    # one camera without the model's file: drawn in the other three, that one named
    (rec / "keypoints" / "other").mkdir()
    for name in rig.names[1:]:
        shutil.copy(rec / "keypoints" / "sapiens" / f"{name}.npz", rec / "keypoints" / "other")
    assert run_cli(base + ["--out", str(tmp_path / "d"), "--model", "keypoints:other"]) == 0
    assert (
        f"warning: --model keypoints:other draws nothing in camera(s) {rig.names[0]}"
        in capsys.readouterr().err
    )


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
    capsys.readouterr()
    assert run_cli(args + ["--frames", frames, "--out", str(mp4_dir), "--mp4", "--fps", "5"]) == 0
    said = capsys.readouterr()
    assert "4 frames at 5 fps" in said.out
    # not a terminal: a line per frame written, so a log shows where a long video is
    assert [line for line in said.err.splitlines() if line.startswith("overlay:")] == [
        f"overlay: {k}/4 frame {f}" for k, f in enumerate((10, 15, 20, 25), 1)
    ]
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
