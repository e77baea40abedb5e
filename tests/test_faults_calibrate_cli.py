"""`mvbench calibrate` faults found before or during the work: an --out that is a folder is refused
before any video is read (it used to throw the finished calibration away with a traceback), and a
cut video is named as the cause instead of blaming another camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.synthetic import BoardRendering, render_board_videos, ring_rig
from faults_util import cli, error_lines

SPEC = "charuco:9x6:70:52:DICT_6X6_250"


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    out = tmp_path_factory.mktemp("calib_videos")
    rig = ring_rig(3, size=(800, 450), seed=4)
    return render_board_videos(rig, SPEC, out, BoardRendering(n_frames=36), seed=2), out


def test_out_folder_is_refused_before_the_work(videos, tmp_path):
    paths, _ = videos
    folder = tmp_path / "calib_out"
    folder.mkdir()
    cams = [f"--camera={n}={p}" for n, p in paths.items()]
    code, err = cli("calibrate", "--board", SPEC, "--out", folder, *cams)
    assert code == 2
    (line,) = error_lines(err)
    assert line == f"mvbench: error: {folder}: --out is a folder; give a file name"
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
    video's frames, so another camera's few board views were reported as its own fault). Footage
    shorter than a calibration can use at all is named as such before any detection."""
    paths, _ = videos
    cut = tmp_path / "cam02_cut.mp4"
    _cut(paths["cam02"], cut, 3)
    cams = [f"--camera=cam01={paths['cam01']}", f"--camera=cam02={cut}", f"--camera=cam03={paths['cam03']}"]
    code, err = cli("calibrate", "--board", SPEC, "--out", tmp_path / "c.toml", *cams)
    assert code == 2 and not (tmp_path / "c.toml").exists()
    (line,) = error_lines(err)
    assert line == (
        f"mvbench: error: {cut}: camera cam02: the footage has only 3 frame(s); a calibration needs "
        f"the board in ≥ 4 views per camera (film longer, or give more images)"
    )
    _cut(paths["cam02"], cut, 8)
    cams = [f"--camera=cam01={paths['cam01']}", f"--camera=cam02={cut}", f"--camera=cam03={paths['cam03']}"]
    out = tmp_path / "c.toml"
    code, err = cli("calibrate", "--board", SPEC, "--out", out, *cams)
    assert code == 2 and not out.exists()
    (line,) = error_lines(err)
    # cam01 has too few board views in the 3 frames every camera was searched over: the line says
    # that cam02's short video is why
    assert line.startswith(f"mvbench: error: {paths['cam01']}: camera cam01: the board was found in only")
    assert "only the first 8 of its 36 frames were searched: camera cam02's video is that short" in line


def test_an_earlier_calibration_survives_a_bad_report_path(videos, tmp_path):
    """``--report`` where nothing can be written (/proc): refused before the work, naming --report,
    and the calibration already at --out untouched (it used to be overwritten first)."""
    from faults_util import hashes

    paths, _ = videos
    out_dir = tmp_path / "calib"
    out_dir.mkdir()
    (out_dir / "calibration.toml").write_text("# an earlier calibration\n")
    before = hashes(out_dir)
    cams = [f"--camera={n}={p}" for n, p in paths.items()]
    code, err = cli(
        "calibrate",
        "--board",
        SPEC,
        "--out",
        out_dir / "calibration.toml",
        "--report",
        "/proc/mvbench_report.json",
        *cams,
    )
    assert code == 2
    (line,) = error_lines(err)
    assert line.startswith("mvbench: error: /proc/mvbench_report.json: --report is not writable")
    assert hashes(out_dir) == before


@pytest.mark.parametrize(
    "args, message",
    [
        (["--camera=../cam01=x.mp4"], "camera name '../cam01' must be a plain name"),
        (["--max-frames", "0"], "--max-frames must be ≥ 1, got 0"),
        (["--max-rms", "-1"], "--max-rms must be a positive RMS in px, got -1"),
    ],
)
def test_bad_options_refused_before_the_work(videos, tmp_path, args, message):
    paths, _ = videos
    cams = [f"--camera={n}={p}" for n, p in paths.items()]
    code, err = cli("calibrate", "--board", SPEC, "--out", tmp_path / "c.toml", *cams, *args)
    assert code == 2 and message in err and len(error_lines(err)) == 1
    assert not (tmp_path / "c.toml").exists()


def test_results_are_replaced_together_or_not_at_all(videos, tmp_path):
    """The TOML, the report and the figures: a write that fails (the report's folder is a file)
    leaves the earlier calibration and report as they were, and no staging folder behind."""
    from calib import calibrate
    from faults_util import hashes
    from calib.write import write_calibration
    from mvbench.errors import InputError

    paths, _ = videos
    rig, rep = calibrate(SPEC, {n: str(p) for n, p in paths.items()})
    out = tmp_path / "calibration.toml"
    out.write_text("# earlier\n")
    (tmp_path / "calibration_report.json").write_text("{}\n")
    blocker = tmp_path / "figs"
    blocker.write_text("a file where the report's folder should be")
    before = hashes(tmp_path)
    with pytest.raises(InputError, match="cannot write"):
        write_calibration(out, blocker / "report.json", rig, rep, None)
    assert hashes(tmp_path) == before
    from mvbench import read_rig

    written = write_calibration(out, tmp_path / "calibration_report.json", rig, rep, None)
    back = read_rig(out)
    assert (
        written == []
        and back.names == rig.names
        and np.allclose(back.K, rig.K)
        and np.allclose(back.t, rig.t)
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "calibration.toml",
        "calibration_report.json",
        "figs",
    ]
