"""`mvbench synth --videos` → `mvbench predict` → `mvbench evaluate` → `mvbench report` on a small
synthetic cohort with rendered videos, with a test-built ONNX model."""

import shutil

import numpy as np
import pytest

from mvbench.cli import main
from mvbench.keypoints import read_keypoints

import models_util as tm
from models_util import IMAGENET as NORM


@pytest.fixture(scope="module")
def video_cohort(tmp_path_factory):
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    root = tmp_path_factory.mktemp("video_cohort")
    write_cohort(
        root / "c",
        SynthConfig(
            subjects=2,
            train_subjects=0,
            recordings_per_session=1,
            frames=30,
            cameras=3,
            image_size=(640, 360),
            seed=3,
        ),
    )
    assert render_cohort_videos(root / "c") == 6
    # keypoint j of this model is where the crop's red channel is brightest: the infant's skin
    model = tm.peak_model(root / "peak.onnx", 17, (192, 256), "heatmap")
    return root, f"onnx:{model}:layout=coco17:{NORM}"


def test_synth_videos_match_the_calibration(video_cohort):
    import cv2

    root, _ = video_cohort
    video = root / "c" / "infant01" / "s1" / "rec01" / "videos" / "cam01.mp4"
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 30
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape == (360, 640, 3)
    # the reference keypoints of the torso land on the drawn body (skin: red ≫ green), not the mat
    kp = read_keypoints(root / "c" / "infant01" / "s1" / "rec01" / "keypoints" / "sapiens" / "cam01.npz")
    neck = np.rint(kp.keypoints[0, 69, :2]).astype(int)
    b, g, r = frame[neck[1], neck[0]].astype(int)
    assert r > g + 30 and r > 150


@pytest.mark.slow
def test_predict_evaluate_report(video_cohort, tmp_path, capsys):
    root, spec = video_cohort
    cohort = tmp_path / "c"
    shutil.copytree(root / "c", cohort)
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--boxes",
                "keypoints:sapiens",
                "--out-source",
                "peak",
                "--no-progress",
            ]
        )
        == 0
    )
    rec = cohort / "infant01" / "s1" / "rec01"
    kp = read_keypoints(rec / "keypoints" / "peak" / "cam02.npz")
    assert kp.layout == "coco17" and kp.frame_index.tolist() == [0, 10, 20] and kp.bbox.shape == (3, 4)
    # every predicted point is on the infant's skin in the decoded frame (the model's brightest red)
    import cv2

    cap = cv2.VideoCapture(str(rec / "videos" / "cam02.mp4"))
    frames = [cap.read()[1] for _ in range(21)]
    cap.release()
    for i, f in enumerate(kp.frame_index):
        x, y = np.rint(kp.keypoints[i, :, :2]).astype(int).T
        red = frames[f][y, x, 2].astype(int)
        assert (red > 150).all()
        assert (kp.keypoints[i, :, 0] >= kp.bbox[i, 0]).all() and (
            kp.keypoints[i, :, 0] <= kp.bbox[i, 2]
        ).all()

    # resumable: a second run keeps every file; another spec into the same source is refused
    capsys.readouterr()
    assert main(["predict", str(cohort), "--model", spec, "--out-source", "peak", "--no-progress"]) == 0
    assert "0 file(s) written (0 frames), 6 kept" in capsys.readouterr().out
    other = spec.replace("layout=coco17", "layout=coco17:refine=none")
    assert main(["predict", str(cohort), "--model", other, "--out-source", "peak", "--no-progress"]) == 2
    assert "use --force or another --out-source" in capsys.readouterr().err

    # evaluate the written files and the same spec run directly (sampled frames only): identical
    out = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                str(cohort),
                "--model",
                "keypoints:peak",
                "--model",
                f"direct={spec}",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    import pandas as pd

    per = pd.read_csv(out / "per_infant.csv")
    a = per[per.model == "peak"].set_index(["subject", "metric"]).value
    b = per[per.model == "direct"].set_index(["subject", "metric"]).value
    assert len(a) > 0 and np.allclose(a.sort_index(), b.sort_index(), equal_nan=True)
    assert np.isfinite(a.xs("reproj_px", level="metric")).all()
    assert main(["report", str(out), "--baseline", "peak", "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "index.md").is_file()


def test_unreadable_video_is_one_line(video_cohort, tmp_path, capsys):
    root, spec = video_cohort
    cohort = tmp_path / "c"
    shutil.copytree(root / "c", cohort)
    bad = cohort / "infant02" / "s1" / "rec01" / "videos" / "cam03.mp4"
    bad.write_bytes(b"not a video")
    capsys.readouterr()
    assert main(["predict", str(cohort), "--model", spec, "--out-source", "peak", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"mvbench: error: {bad}: video not found or unreadable"]
    # files finished before the bad one are whole and kept; nothing half-written
    done = sorted(p.name for p in (cohort / "infant01" / "s1" / "rec01" / "keypoints" / "peak").glob("*"))
    assert done == ["cam01.npz", "cam02.npz", "cam03.npz"]


def test_predict_all_frames_and_csv_boxes(video_cohort, tmp_path):
    root, spec = video_cohort
    cohort = tmp_path / "c"
    shutil.copytree(root / "c", cohort)
    for p in cohort.glob("*/*/*/videos/cam0[23].mp4"):
        p.unlink()  # cameras without video are skipped, not errors
    rows = ["recording,camera,frame,x0,y0,x1,y1"] + [
        f"infant01/s1/rec01,cam01,{f},100,50,400,300" for f in range(0, 30, 2)
    ]
    (tmp_path / "boxes.csv").write_text("\n".join(rows) + "\n")
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--boxes",
                str(tmp_path / "boxes.csv"),
                "--out-source",
                "peak",
                "--frames",
                "all",
                "--no-progress",
            ]
        )
        == 0
    )
    kp = read_keypoints(cohort / "infant01" / "s1" / "rec01" / "keypoints" / "peak" / "cam01.npz")
    assert kp.frame_index.tolist() == list(range(30))
    has_box = kp.frame_index % 2 == 0
    assert np.allclose(kp.bbox[has_box], [100, 50, 400, 300]) and np.isnan(kp.bbox[~has_box]).all()
    assert (kp.keypoints[~has_box, :, 2] == 0).all() and (kp.keypoints[has_box, :, 2] > 0).all()
    # infant02 has no CSV rows: every frame is a missing detection, the file is still written
    kp2 = read_keypoints(cohort / "infant02" / "s1" / "rec01" / "keypoints" / "peak" / "cam01.npz")
    assert len(kp2) == 30 and (kp2.keypoints[..., 2] == 0).all()


def test_predict_module_factory(video_cohort, tmp_path):
    """A `module:` factory returning a TopDownModel (how a lab's own model plugs in) predicts the same."""
    root, spec = video_cohort
    cohort = tmp_path / "c"
    shutil.copytree(root / "c", cohort)
    model = root / "peak.onnx"
    factory = (
        f"module:mvbench.models.source:onnx_source:path='{model}',layout='coco17',rgb='1',"
        f"mean='123.675,116.28,103.53',std='58.395,57.12,57.375'"
    )
    assert main(["predict", str(cohort), "--model", factory, "--out-source", "fac", "--no-progress"]) == 0
    assert main(["predict", str(cohort), "--model", spec, "--out-source", "direct", "--no-progress"]) == 0
    kp = cohort / "infant02" / "s1" / "rec01" / "keypoints"
    a, b = read_keypoints(kp / "fac" / "cam01.npz"), read_keypoints(kp / "direct" / "cam01.npz")
    assert np.array_equal(a.keypoints, b.keypoints) and np.array_equal(a.bbox, b.bbox)
    assert (
        main(["predict", str(cohort), "--model", "keypoints:sapiens", "--out-source", "x", "--no-progress"])
        == 2
    )


def test_synth_cli_videos(tmp_path):
    assert (
        main(
            [
                "synth",
                str(tmp_path / "c"),
                "--subjects",
                "1",
                "--train-subjects",
                "0",
                "--recordings",
                "1",
                "--frames",
                "5",
                "--cameras",
                "2",
                "--no-board-videos",
                "--videos",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "c" / "infant01" / "s1" / "rec01" / "videos").iterdir()) == [
        "cam01.mp4",
        "cam02.mp4",
    ]


def test_every_detection_is_a_person_and_resume_follows_the_inputs(video_cohort, tmp_path, capsys):
    """A detector's several people → the several-people form with their scores; the resume stamp
    holds the content of the model file and of the boxes: a changed detector (same path, same
    mtime) redoes the files, an unchanged one keeps them."""
    import os

    root, spec = video_cohort
    cohort = tmp_path / "c"
    shutil.copytree(root / "c", cohort)
    for p in cohort.glob("infant02/*/*/videos/*.mp4"):
        p.unlink()
    # letterboxed 640x360 → 640x640 (pad 140 px at the top): two people, the larger detected more confidently
    cand = np.array([[320, 320, 300, 300, 0.9], [200, 300, 120, 160, 0.6]] + [[0, 0, 1, 1, 0.0]] * 4)
    det = tm.constant_detector(tmp_path / "det.onnx", cand)
    args = [
        "predict",
        str(cohort),
        "--model",
        spec,
        "--boxes",
        str(det),
        "--out-source",
        "det",
        "--no-progress",
        "--device",
        "cpu",
    ]
    capsys.readouterr()
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "model ran on onnxruntime CPUExecutionProvider (3 file(s), in this process)" in out
    kp = read_keypoints(cohort / "infant01" / "s1" / "rec01" / "keypoints" / "det" / "cam01.npz")
    assert kp.multi and kp.keypoints.shape == (3, 2, 17, 3)
    assert np.allclose(kp.bbox[0], [[170, 30, 470, 330], [140, 80, 260, 240]])
    with np.load(cohort / "infant01" / "s1" / "rec01" / "keypoints" / "det" / "cam01.npz") as z:
        assert np.allclose(z["box_score"], [[0.9, 0.6]] * 3) and "inputs" in z.files
    assert main(args) == 0 and "0 file(s) written (0 frames), 3 kept" in capsys.readouterr().out
    st = det.stat()
    cand[1, 4] = 0.7
    tm.constant_detector(det, cand)
    os.utime(det, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert main(args) == 0
    assert "3 file(s) written (9 frames), 3 redone (model file or boxes changed)" in capsys.readouterr().out
    with np.load(cohort / "infant01" / "s1" / "rec01" / "keypoints" / "det" / "cam01.npz") as z:
        assert np.allclose(z["box_score"], [[0.9, 0.7]] * 3)


def test_boxes_from_the_triangulated_reference(video_cohort, tmp_path):
    """`--boxes triangulated:SOURCE`: the subject's 3D reference projected into each camera; the
    predicted points lie on the infant and inside those boxes."""
    import cv2

    from mvbench.cohort import load_cohort
    from mvbench.models.boxes import keypoint_extent
    from mvbench.synth import load_ground_truth
    from mvbench.triangulation import Triangulation, write_triangulation

    root, spec = video_cohort
    cohort = tmp_path / "c"
    shutil.copytree(root / "c", cohort)
    for rec in load_cohort(cohort).recordings:
        world = load_ground_truth(rec.ground_truth_path)["keypoints_3d"][::10]
        T, J = world.shape[:2]
        tri = Triangulation(world, np.ones((3, T, J)), np.ones((T, J)), np.full((T, J), 3), 0)
        write_triangulation(
            rec.path / "triangulated" / "truth.npz",
            tri,
            np.arange(0, 30, 10),
            "goliath308",
            rec.session.cameras,
            method="robust",
            sigma_mm=150.0,
            conf_gate=0.5,
            refine=False,
        )
    assert (
        main(
            [
                "predict",
                str(cohort),
                "--model",
                spec,
                "--boxes",
                "triangulated:truth",
                "--out-source",
                "tri",
                "--no-progress",
            ]
        )
        == 0
    )
    rec = load_cohort(cohort).recordings[0]
    kp = read_keypoints(rec.keypoint_path("tri", "cam02"))
    cam = rec.session.rig()["cam02"]
    world = load_ground_truth(rec.ground_truth_path)["keypoints_3d"][::10]
    uv = np.stack([cv2.projectPoints(w, cam.rvec, cam.t, cam.K, cam.dist)[0][:, 0] for w in world])
    assert not kp.multi and np.allclose(
        kp.bbox, keypoint_extent(np.concatenate([uv, np.ones_like(uv[..., :1])], -1)), atol=1e-3
    )
    cap = cv2.VideoCapture(str(rec.video_path("cam02")))
    frames = [cap.read()[1] for _ in range(21)]
    cap.release()
    for i, f in enumerate(kp.frame_index):
        x, y = np.rint(kp.keypoints[i, :, :2]).astype(int).T
        assert (frames[f][y, x, 2].astype(int) > 150).all()
