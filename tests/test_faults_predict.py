"""`mvbench predict`'s inputs and outputs (issue 32): a boxes CSV checked against the cohort, a video
shorter than its header warned about, a resume that notices a re-exported model file or changed
boxes, and output folders that cannot or must not be written refused before any work.

Each refused case exits 2 with one line and leaves the cohort exactly as it was (hashed).
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from faults_util import cli, cli_output, copy_tree, error_lines, faststart_truncated, hashes
import models_util as tm

ROWS = "recording,camera,frame,x0,y0,x1,y1"


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    """One infant, two cameras, 30 rendered frames, and a test-built ONNX model (coco17)."""
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    root = tmp_path_factory.mktemp("predict_faults")
    write_cohort(
        root / "c",
        SynthConfig(
            subjects=1,
            train_subjects=0,
            recordings_per_session=1,
            frames=30,
            cameras=2,
            image_size=(320, 240),
            seed=3,
        ),
    )
    assert render_cohort_videos(root / "c") == 2
    model = tm.peak_model(root / "peak.onnx", 17, (64, 48), "heatmap")
    return root, f"onnx:{model}:layout=coco17"


@pytest.fixture
def cohort(videos, tmp_path):
    return copy_tree(videos[0] / "c", tmp_path / "c")


def _predict(cohort, spec, *extra):
    return cli("predict", cohort, "--model", spec, "--out-source", "peak", "--no-progress", *extra)


def _csv(path, *rows):
    path.write_text("\n".join([ROWS, *rows]) + "\n")
    return path


BAD_CSV = {
    "text_cell": (["infant01/s1/rec01,cam01,0,10,20,abc,200"], "line 2: x1 = 'abc' is not a number"),
    "empty_cell": (["infant01/s1/rec01,cam01,0,10,20,,200"], "line 2: x1 is empty"),
    "header_only": ([], "boxes CSV has a header but no rows"),
    "seconds": (
        [f"infant01/s1/rec01,cam01,{t:.4f},10,20,200,200" for t in (0.0, 1 / 30, 2 / 30)],
        "line 3: frame 0.0333 is not a frame number (whole, ≥ 0, counted from 0 in the video); times in "
        "seconds are not frame numbers",
    ),
    "names_match_nothing": (
        ["rec01,cam01,0,10,20,200,200", "infant01/s1/rec01,camA,0,10,20,200,200"],
        "no row names a recording and camera of the cohort (the file has infant01/s1/rec01 camA, "
        "rec01 cam01; the cohort has infant01/s1/rec01 cam01, infant01/s1/rec01 cam02",
    ),
    "inverted_box": (
        ["infant01/s1/rec01,cam01,0,200,20,10,200"],
        "line 2: box [200.0, 20.0, 10.0, 200.0]: boxes must be finite with x1 > x0 and y1 > y0",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_boxes_csv_refused_naming_file_and_line(videos, cohort, tmp_path, case):
    """Silent wrong: names matching nothing or a header only gave empty predictions and exit 0;
    frame times in seconds left 2/3 of the frames empty; a text cell was an internal error."""
    rows, want = BAD_CSV[case]
    boxes = _csv(tmp_path / "boxes.csv", *rows)
    before = hashes(cohort)
    code, err = _predict(cohort, videos[1], "--boxes", boxes)
    assert code == 2, err
    (line,) = error_lines(err)
    assert line.startswith(f"mvbench: error: {boxes}: {want}"), line
    assert "internal error" not in err and hashes(cohort) == before


def test_boxes_csv_warns_naming_the_cameras_without_rows(videos, cohort, tmp_path):
    boxes = _csv(
        tmp_path / "boxes.csv",
        *[f"infant01/s1/rec01,cam01,{f},60,40,260,220" for f in range(0, 30, 10)],
        "infant09/s1/rec01,cam01,0,60,40,260,220",
    )
    code, err = _predict(cohort, videos[1], "--boxes", boxes)
    assert code == 0, err
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert warnings == [
        f"warning: {boxes}: 1 recording/camera name(s) match nothing in the cohort, their rows are not used: "
        f"infant09/s1/rec01 cam01",
        f"warning: {boxes}: no box for 1 of 2 camera(s) with video, which get no keypoints: infant01/s1/rec01 cam02",
    ]
    from mvbench.keypoints import read_keypoints

    kp = read_keypoints(cohort / "infant01" / "s1" / "rec01" / "keypoints" / "peak" / "cam02.npz")
    assert (kp.keypoints[..., 2] == 0).all()  # as the warning says


def test_truncated_video_is_warned_naming_file_and_frames(videos, cohort):
    """Silent wrong: a truncated video gave fewer frames with no word."""
    video = cohort / "infant01" / "s1" / "rec01" / "videos" / "cam02.mp4"
    assert faststart_truncated(video, 0.5) == 30
    code, err = _predict(cohort, videos[1])
    assert code == 0, err
    from mvbench.keypoints import read_keypoints

    got = read_keypoints(
        cohort / "infant01" / "s1" / "rec01" / "keypoints" / "peak" / "cam02.npz"
    ).frame_index
    assert got.tolist() and got.max() < 20  # decoding stopped early
    (line,) = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    missing = [f for f in range(0, 30, 10) if f not in got.tolist()]
    assert line == (
        f"warning: {video}: the video declares 30 frames but decoding stopped after frame "
        f"{line.split('after frame ')[1].split(' ')[0]} ({len(missing)} of 3 frames asked for, "
        f"{missing[0]}–{missing[-1]}, have no output): a truncated copy?"
    )
    assert int(line.split("after frame ")[1].split(" ")[0]) >= got.max()


def test_resume_notices_a_reexported_model_and_changed_boxes(videos, cohort, tmp_path):
    """Silent wrong: the resume kept stale outputs ("6 kept from an earlier run") after the ONNX file
    was re-exported at the same path (same mtime) or the boxes CSV changed."""
    model = tmp_path / "model.onnx"
    shutil.copy(videos[0] / "peak.onnx", model)
    spec = f"onnx:{model}:layout=coco17"
    boxes = _csv(
        tmp_path / "boxes.csv",
        *[f"infant01/s1/rec01,{c},{f},60,40,260,220" for c in ("cam01", "cam02") for f in (0, 10, 20)],
    )
    args = ["predict", cohort, "--model", spec, "--boxes", boxes, "--out-source", "peak", "--no-progress"]
    assert cli(*args)[0] == 0
    code, out, err = cli_output(*args)
    assert code == 0 and "0 file(s) written (0 frames), 2 kept from an earlier run" in out, err
    st = model.stat()
    tm.peak_model(model, 17, (64, 48), "heatmap", gain=0.5)  # re-exported: other weights at the same path
    os.utime(model, ns=(st.st_atime_ns, st.st_mtime_ns))
    code, out, err = cli_output(*args)
    assert code == 0 and "2 file(s) written (6 frames), 2 redone (model file or boxes changed)" in out, err
    _csv(
        boxes, *[f"infant01/s1/rec01,{c},{f},61,40,260,220" for c in ("cam01", "cam02") for f in (0, 10, 20)]
    )
    code, out, err = cli_output(*args)
    assert code == 0 and "2 file(s) written (6 frames), 2 redone (model file or boxes changed)" in out, err
    with np.load(cohort / "infant01" / "s1" / "rec01" / "keypoints" / "peak" / "cam01.npz") as z:
        assert np.allclose(z["bbox"][0], [61, 40, 260, 220])


def test_out_source_that_is_the_boxes_source_or_a_file(videos, cohort):
    before = hashes(cohort)
    code, err = cli(
        "predict",
        cohort,
        "--model",
        videos[1],
        "--boxes",
        "keypoints:sapiens",
        "--out-source",
        "sapiens",
        "--no-progress",
    )
    assert code == 2
    assert error_lines(err) == [
        "mvbench: error: --out-source sapiens is the source the boxes are read from (--boxes "
        "keypoints:sapiens): its files would be overwritten while they are read; choose "
        "another --out-source"
    ]
    target = cohort / "infant01" / "s1" / "rec01" / "keypoints" / "peak"
    target.write_text("a file where the source's folder goes\n")
    before = hashes(cohort)
    code, err = _predict(cohort, videos[1])
    assert code == 2
    assert error_lines(err) == [
        f"mvbench: error: {target}: --out-source is a file; give a folder (the command writes "
        f"several files in it)"
    ]
    assert hashes(cohort) == before


def test_boxes_path_that_is_a_folder(videos, cohort, tmp_path):
    folder = tmp_path / "boxes.csv"
    folder.mkdir()
    before = hashes(cohort)
    code, err = _predict(cohort, videos[1], "--boxes", folder)
    assert code == 2 and error_lines(err) == [f"mvbench: error: {folder}: is a folder, not a boxes CSV file"]
    assert hashes(cohort) == before
