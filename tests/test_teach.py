"""`mvbench distill teach`: the distillation teacher cache from test-built pose and dense ONNX models."""

import shutil

import numpy as np
import pytest

from distill.teach import TeachNets, teach_labels
from distill.teachers.cached import CachedTeacher, read_label
from mvbench.cli import main
from mvbench.models.dense import load_dense
from mvbench.models.source import load_pose_source

import models_util as tm
from models_util import IMAGENET as NORM


def _models(tmp_path, wh=(192, 256)):
    pose = tm.peak_model(tmp_path / "pose.onnx", 308, wh, "heatmap")
    specs = {
        t: f"onnx:{tm.dense_model(tmp_path / f'{t}.onnx', wh, t)}:{NORM}" for t in ("depth", "normals", "seg")
    }
    return f"onnx:{pose}:layout=goliath308:{NORM}", specs


def test_labels_put_keypoints_and_maps_in_the_cache_crop(tmp_path):
    W, H = 640, 480
    red = np.array([[300.3, 200.7], [310.8, 190.1]])
    frames = tm.spot_frames(red[:, None], [(0, 0, 255)], (W, H), sigma_px=8)
    bbox = np.stack(
        [
            [250, 120, 380, 330],
            [np.nan] * 4,
        ]
    ).astype(float)
    bbox[1] = [260, 110, 390, 320]
    pose_spec, specs = _models(tmp_path)
    pose = load_pose_source(pose_spec)
    dense = {t: load_dense(t, s) for t, s in specs.items()}
    nets = TeachNets(pose, dense["depth"], dense["normals"], dense["seg"])
    labels = teach_labels(nets, list(frames), bbox, (256, 192), det_score=np.array([0.8, 0.6]))
    assert [label.det_score for label in labels] == pytest.approx([0.8, 0.6])
    for k, label in enumerate(labels):
        # expected crop position: the centre convention of distill.crop (u' = (u − x0)·W/w − ½)
        cx, cy = (bbox[k, :2] + bbox[k, 2:]) / 2
        w, h = (bbox[k, 2:] - bbox[k, :2]) * 1.25
        w, h = (w, w / 0.75) if w > 0.75 * h else (h * 0.75, h)
        expect = ((red[k, 0] - (cx - w / 2)) * 192 / w - 0.5, (red[k, 1] - (cy - h / 2)) * 256 / h - 0.5)
        assert label.keypoints.shape == (308, 3)
        assert np.abs(label.keypoints[:, :2] - expect).max() <= 1.0
        assert label.depth.shape == (256, 192) and label.segmentation.shape == (256, 192)
        iy, ix = int(round(expect[1])), int(round(expect[0]))
        assert label.mask[iy, ix] and not label.mask[5, 5]  # the spot is class 3, the dark corner background
        assert label.segmentation[iy, ix] == 3 and label.segmentation[5, 5] == 0
        assert np.isnan(label.depth[5, 5]) and np.nanargmax(label.depth) // 192 in range(iy - 3, iy + 4)
        assert np.allclose(np.linalg.norm(label.normals[label.mask], axis=-1), 1, atol=1e-5)
        assert 0 < label.mask_area_px < w * h and not label.touches_edge
    # the excluded class ids are configuration: excluding class 3 leaves no infant mask
    none = teach_labels(nets, list(frames), bbox, (256, 192), mask_exclude=(3,))
    assert not none[0].mask.any()


@pytest.mark.slow
def test_distill_teach_cli_writes_a_readable_cache(tmp_path, capsys):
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
            image_size=(640, 360),
            seed=5,
        ),
    )
    render_cohort_videos(tmp_path / "c")
    pose_spec, specs = _models(tmp_path)
    args = [
        "distill",
        "teach",
        str(tmp_path / "c"),
        "--pose",
        pose_spec,
        "--depth",
        specs["depth"],
        "--normals",
        specs["normals"],
        "--seg",
        specs["seg"],
        "--out",
        str(tmp_path / "cache"),
    ]
    assert main(args) == 0
    assert "4 label(s) written" in capsys.readouterr().out  # 2 cameras × frames 0, 10
    from mvbench.cohort import load_cohort

    rec = load_cohort(tmp_path / "c").recordings[0]
    teacher = CachedTeacher(tmp_path / "cache")
    label = teacher.label(rec, "cam01", 10, crop_hw=(256, 192))
    assert label is not None and label.keypoints.shape == (308, 3) and label.mask.any()
    assert np.allclose(
        label.bbox, read_label(tmp_path / "cache" / "infant01" / "s1" / "rec01" / "cam01" / "000010.npz").bbox
    )
    assert main(args) == 0 and "0 label(s) written, 4 kept" in capsys.readouterr().out
    shutil.rmtree(tmp_path / "cache")


def test_teach_refuses_boxes_with_several_people(tmp_path, capsys):
    """The cache labels the subject: a CSV with two boxes on a frame does not say which is the infant."""
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    write_cohort(
        tmp_path / "c",
        SynthConfig(
            subjects=1,
            train_subjects=0,
            recordings_per_session=1,
            frames=3,
            cameras=1,
            image_size=(320, 240),
            seed=5,
        ),
    )
    render_cohort_videos(tmp_path / "c")
    (tmp_path / "b.csv").write_text(
        "recording,camera,frame,x0,y0,x1,y1\n"
        "infant01/s1/rec01,cam01,0,10,10,100,100\ninfant01/s1/rec01,cam01,0,50,50,200,200\n"
    )
    pose_spec, specs = _models(tmp_path)
    capsys.readouterr()
    assert (
        main(
            [
                "distill",
                "teach",
                str(tmp_path / "c"),
                "--pose",
                pose_spec,
                "--depth",
                specs["depth"],
                "--normals",
                specs["normals"],
                "--seg",
                specs["seg"],
                "--out",
                str(tmp_path / "cache"),
                "--boxes",
                str(tmp_path / "b.csv"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gives several people per frame" in err[0] and "triangulated:SOURCE" in err[0]
    assert not (tmp_path / "cache").exists()
