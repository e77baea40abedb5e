"""Distillation heads as mvbench model sources: registered entry points, deterministic base head,
2D = the 3D projected through the calibrated camera (checked against OpenCV), checkpoints."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.synth import load_ground_truth


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("cohort")
    write_cohort(
        path,
        SynthConfig(subjects=1, train_subjects=3, frames=60, cameras=2, recordings_per_session=1, seed=4),
        overwrite=True,
    )
    return path


@pytest.fixture(scope="module")
def small_cfg(cohort, tmp_path_factory):
    from distill.config import dump_config
    from distill.demo import demo_config

    cfg = demo_config(
        cohort,
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        optim={"batch_size": 2, "steps": 1, "warmup_steps": 0},
        features={"token_dim": 32, "hidden": 32},
        train={"val_every": 1, "val_batches": 1, "log_every": 1, "ckpt_every": 1, "progress": False},
    )
    path = tmp_path_factory.mktemp("cfg") / "train.toml"
    path.write_text(dump_config(cfg.absolute()))
    return cfg, path


def _heldout(cohort):
    from mvbench.cohort import load_cohort

    return load_cohort(cohort).subject("infant01").recordings[0]


def test_entry_points_resolve():
    from mvbench.sources import resolve

    assert resolve("base").name == "base"


def test_base_is_deterministic_and_projects_like_opencv(cohort, small_cfg):
    from distill import components
    from distill.model_source import base_source

    rec = _heldout(cohort)
    frames = np.array([0, 10, 20, 30, 999])  # 999 is past the recording's end
    a = base_source(str(small_cfg[1])).predict(rec, "cam02", frames)
    components._base_head.cache_clear()  # refit from scratch
    b = base_source(str(small_cfg[1])).predict(rec, "cam02", frames)
    assert a.layout == "goliath308" and a.frame_index.tolist() == [0, 10, 20, 30]
    assert np.array_equal(a.keypoints, b.keypoints) and np.array_equal(a.keypoints_3d, b.keypoints_3d)
    cam = rec.session.rig()["cam02"]
    ref, _ = cv2.projectPoints(
        a.keypoints_3d.reshape(-1, 3).astype(np.float64),
        np.zeros(3),
        np.zeros(3),
        np.asarray(cam.K, np.float64),
        np.asarray(cam.dist, np.float64),
    )
    np.testing.assert_allclose(a.keypoints[..., :2].reshape(-1, 2), ref.reshape(-1, 2), atol=1e-2)
    assert np.all(a.keypoints_3d[..., 2] > 0)
    assert rec.session.rig()["cam02"] is not None and b.keypoints.shape == (4, 308, 3)


def test_base_head_is_biased_toward_adults(cohort, small_cfg):
    """The base head sees apparent size only and its prior is adult: it places an adult-sized body
    farther away (root depth > true), with a Procrustes-aligned error of centimetres, not metres."""
    from distill.model_source import base_source
    from mvbench.layouts import joint_set
    from mvbench.metrics import pa_mpjpe

    rec = _heldout(cohort)
    kp = base_source(str(small_cfg[1])).predict(rec, "cam01", np.arange(0, 60, 10))
    gt = load_ground_truth(rec.ground_truth_path)
    cam = rec.session.rig()["cam01"]
    true_cam = gt["keypoints_3d"][kp.frame_index] @ np.asarray(cam.R).T + cam.t
    core = joint_set("core11", "goliath308")
    depth_ratio = np.median(kp.keypoints_3d[:, core, 2] / true_cam[:, core, 2])
    # measured (cohort seed 4, cam01): depth ratio 1.84, PA-MPJPE 45.3 mm; cohort seeds 4–6 on both
    # cameras: ratio 1.30–1.84, 28.8–55.3 mm. The bands are that spread plus ~15 %.
    assert 1.15 < depth_ratio < 2.1
    err, skipped = pa_mpjpe(kp.keypoints_3d[:, core], true_cam[:, core])
    assert skipped == 0 and 25.0 < np.mean(err) < 65.0


def test_checkpoint_source(cohort, small_cfg, tmp_path):
    from distill.checkpoint import latest_checkpoint
    from distill.model_source import checkpoint_source
    from distill.train import train

    res = train(small_cfg[0], tmp_path / "run")
    src_dir = checkpoint_source(tmp_path / "run")
    src_file = checkpoint_source(latest_checkpoint(tmp_path / "run"))
    assert src_dir.name == "run"
    rec = _heldout(cohort)
    a = src_dir.predict(rec, "cam01", np.array([0, 10]))
    b = src_file.predict(rec, "cam01", np.array([0, 10]))
    assert np.array_equal(a.keypoints_3d, b.keypoints_3d)
    import jax

    for x, y in zip(jax.tree_util.tree_leaves(res.head), jax.tree_util.tree_leaves(src_dir.head)):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    assert src_dir.fingerprint(rec) == src_file.fingerprint(rec)
    with pytest.raises(InputError, match="no distillation checkpoint"):
        checkpoint_source(tmp_path)
