"""`mvbench distill teach`'s resume notices changed inputs (issue 32, "Resumes that notice changes"):
the teacher cache kept the labels of a re-exported model file; now each camera folder's stamp (the
model files' and the boxes' content) must match, or the camera is labelled afresh."""

from __future__ import annotations

import os

from faults_util import cli_output
import models_util as tm


def test_teach_relabels_after_a_reexported_model_and_keeps_otherwise(tmp_path):
    from distill.teachers.cached import read_label
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    write_cohort(
        tmp_path / "c",
        SynthConfig(
            subjects=1,
            train_subjects=0,
            recordings_per_session=1,
            frames=20,
            cameras=2,
            image_size=(320, 240),
            seed=5,
        ),
    )
    render_cohort_videos(tmp_path / "c")
    wh = (48, 64)
    pose = tm.peak_model(tmp_path / "pose.onnx", 308, wh, "heatmap")
    dense = {t: tm.dense_model(tmp_path / f"{t}.onnx", wh, t) for t in ("depth", "normals", "seg")}
    args = [
        "distill",
        "teach",
        tmp_path / "c",
        "--pose",
        f"onnx:{pose}:layout=goliath308",
        "--depth",
        f"onnx:{dense['depth']}",
        "--normals",
        f"onnx:{dense['normals']}",
        "--seg",
        f"onnx:{dense['seg']}",
        "--out",
        tmp_path / "cache",
        "--crop",
        "64x48",
    ]
    code, out, err = cli_output(*args)
    assert code == 0 and "4 label(s) written, 0 kept" in out, err  # 2 cameras × frames 0, 10
    label = tmp_path / "cache" / "infant01" / "s1" / "rec01" / "cam01" / "000010.npz"
    first = label.stat().st_ino
    assert read_label(label).keypoints.shape == (308, 3)
    code, out, err = cli_output(*args)
    assert code == 0 and "0 label(s) written, 4 kept" in out, err
    st = pose.stat()
    tm.peak_model(pose, 308, wh, "heatmap", gain=0.8)  # re-exported at the same path, same mtime
    os.utime(pose, ns=(st.st_atime_ns, st.st_mtime_ns))
    code, out, err = cli_output(*args)
    assert code == 0, err
    assert "4 label(s) written (2 camera(s) labelled afresh: models or boxes changed), 0 kept" in out
    assert label.stat().st_ino != first  # written anew (atomically: a new file)


def test_teach_warns_of_a_video_shorter_than_its_header(tmp_path):
    """A truncated video gave fewer teacher labels with no word: the run warns naming the file, the
    frames it declares and the frames asked for that have no label."""
    from faults_util import faststart_truncated
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    write_cohort(
        tmp_path / "c",
        SynthConfig(
            subjects=1,
            train_subjects=0,
            recordings_per_session=1,
            frames=30,
            cameras=2,
            image_size=(320, 240),
            seed=5,
        ),
    )
    render_cohort_videos(tmp_path / "c")
    video = tmp_path / "c" / "infant01" / "s1" / "rec01" / "videos" / "cam02.mp4"
    assert faststart_truncated(video, 0.4) == 30
    wh = (48, 64)
    pose = tm.peak_model(tmp_path / "pose.onnx", 308, wh, "heatmap")
    dense = {t: tm.dense_model(tmp_path / f"{t}.onnx", wh, t) for t in ("depth", "normals", "seg")}
    code, out, err = cli_output(
        "distill",
        "teach",
        tmp_path / "c",
        "--pose",
        f"onnx:{pose}:layout=goliath308",
        "--depth",
        f"onnx:{dense['depth']}",
        "--normals",
        f"onnx:{dense['normals']}",
        "--seg",
        f"onnx:{dense['seg']}",
        "--out",
        tmp_path / "cache",
        "--crop",
        "64x48",
    )
    assert code == 0, err
    labels = sorted(
        p.stem for p in (tmp_path / "cache" / "infant01" / "s1" / "rec01" / "cam02").glob("*.npz")
    )
    full = sorted(p.stem for p in (tmp_path / "cache" / "infant01" / "s1" / "rec01" / "cam01").glob("*.npz"))
    assert len(labels) < len(full) == 3
    warned = [ln for ln in (out + err).splitlines() if str(video) in ln]
    assert len(warned) == 1, out + err
    assert "declares 30 frames but decoding stopped after frame" in warned[0] and "truncated" in warned[0]
    assert f"{len(full) - len(labels)} of 3 frames asked for" in warned[0]
