"""`mvbench calibrate` faults found before or during the work: an --out that is a folder is refused
before any video is read (it used to throw the finished calibration away with a traceback), and a
cut video is named as the cause instead of blaming another camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.synthetic import render_board_videos, ring_rig
from faults_util import cli, error_lines

SPEC = "charuco:9x6:70:52:DICT_6X6_250"


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    out = tmp_path_factory.mktemp("calib_videos")
    rig = ring_rig(3, size=(800, 450), seed=4)
    return render_board_videos(rig, SPEC, out, n_frames=36, seed=2), out


def test_out_folder_is_refused_before_the_work(videos, tmp_path):
    paths, _ = videos
    folder = tmp_path / "calib_out"
    folder.mkdir()
    cams = [f"--camera={n}={p}" for n, p in paths.items()]
    code, err = cli("calibrate", "--board", SPEC, "--out", folder, *cams)
    assert code == 2
    (line,) = error_lines(err)
    assert line == (f"mvbench: error: {folder}: --out is a folder; give a file name, e.g. --out "
                    f"{folder / 'calibration.toml'}")
    assert list(folder.iterdir()) == []
    code, err = cli("calibrate", "--board", SPEC, "--out", tmp_path / "c.toml", "--report", folder, *cams)
    assert code == 2 and "--report is a folder" in err


def _cut(src, dst, n_frames):
    cap = cv2.VideoCapture(str(src))
    ok, frame = cap.read()
    h, w = frame.shape[:2]
    wr = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (w, h))
    for _ in range(n_frames):
        wr.write(frame)
        ok, frame = cap.read()
        if not ok:
            break
    wr.release()
    cap.release()


def test_cut_video_is_named(videos, tmp_path):
    """Worst #9: a cut video blamed the wrong camera (every camera is searched over the shortest
    video's frames, so another camera's few board views were reported as its own fault)."""
    paths, _ = videos
    cut = tmp_path / "cam02_cut.mp4"
    _cut(paths["cam02"], cut, 3)
    cams = [f"--camera=cam01={paths['cam01']}", f"--camera=cam02={cut}", f"--camera=cam03={paths['cam03']}"]
    out = tmp_path / "c.toml"
    code, err = cli("calibrate", "--board", SPEC, "--out", out, *cams)
    assert code == 2 and not out.exists()
    (line,) = error_lines(err)
    # cam01 has too few board views in the 3 frames every camera was searched over: the line says
    # that cam02's short video is why
    assert line.startswith(f"mvbench: error: {paths['cam01']}: camera cam01: the board was found in only")
    assert "only the first 3 of its 36 frames were searched: camera cam02's video is that short" in line
