"""The training loop: masked rows stay bit-identical, λ_ss mode changes them, kill-and-resume is
bit-identical, two devices agree with one, logs have the reports schema, and a short run makes
held-out infants better than the base head."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from distill.demo import demo_config
from mvbench.synth import load_ground_truth


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("cohort")
    write_cohort(
        path,
        SynthConfig(subjects=2, train_subjects=4, frames=120, cameras=3, recordings_per_session=1, seed=3),
        overwrite=True,
    )
    return path


def _cfg(cohort, **over):
    base = dict(
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        optim={"batch_size": 2, "steps": 4, "warmup_steps": 1, "lr": 1e-3},
        features={"token_dim": 32, "hidden": 32},
        train={"val_every": 2, "val_batches": 1, "log_every": 1, "ckpt_every": 2, "progress": False},
    )
    for k, v in over.items():
        base.setdefault(k, {}).update(v)
    return demo_config(cohort, **base)


def heldout_metrics(source, cohort_path, stride: int = 10) -> dict:
    """Pooled over held-out infants' cameras and strided frames: body PCK@10 against the ``sapiens``
    reference in the same view (mvbench.metrics.pck) and PA-MPJPE core11 of the camera-frame 3D
    against the true world 3D (mvbench.metrics.pa_mpjpe, Umeyama with scale)."""
    from distill.truth import session_role
    from mvbench.cohort import load_cohort
    from mvbench.layouts import joint_set
    from mvbench.metrics import pa_mpjpe, pck

    core = joint_set("core11", "goliath308")
    hits = n_all = 0
    errs = []
    for session in load_cohort(cohort_path).sessions:
        if session_role(session) != "heldout":
            continue
        for rec in session.recordings:
            gt = load_ground_truth(rec.ground_truth_path)
            for cam in session.cameras:
                ref = rec.load("sapiens", cam)
                fi = ref.frame_index[ref.frame_index % stride == 0]
                kp = source.predict(rec, cam, fi)
                pos = np.searchsorted(ref.frame_index, kp.frame_index)
                frac, n = pck(kp.keypoints[:, :70], ref.keypoints[pos, :70], 10.0)
                hits, n_all = hits + frac * n, n_all + n
                g = gt["keypoints_3d"][np.searchsorted(gt["frame_index"], kp.frame_index)]
                e, _ = pa_mpjpe(kp.keypoints_3d[:, core], g[:, core])
                errs.append(e)
    return {"pck10_body": hits / n_all, "pa_mpjpe_core11_mm": float(np.nanmean(np.concatenate(errs)))}


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def _ss_rows(layout):
    return np.r_[np.arange(layout.size)[layout.slice("shape")], np.arange(layout.size)[layout.slice("scale")]]


@pytest.fixture(scope="module")
def runs(cohort, tmp_path_factory):
    """One run of 4 updates straight through, and one "killed" after its step-2 checkpoint and
    resumed to 4."""
    from distill.train import RunPolicy, train

    root = tmp_path_factory.mktemp("runs")
    cfg = _cfg(cohort)
    straight = train(cfg, root / "a", steps=4)
    train(cfg, root / "b", steps=2)
    resumed = train(cfg, root / "b", steps=4, policy=RunPolicy(resume=True))
    return cfg, root, straight, resumed


def test_masked_rows_identical_others_change(runs):
    from distill import components

    cfg, _, res, _ = runs
    base = components.base_head_for(cfg.absolute())
    ss = _ss_rows(base.layout)
    w0, w1 = np.asarray(base.lin2.weight), np.asarray(res.head.lin2.weight)
    assert np.array_equal(w0[ss], w1[ss])
    assert np.array_equal(np.asarray(base.lin2.bias)[ss], np.asarray(res.head.lin2.bias)[ss])
    assert np.array_equal(np.asarray(base.init_offset)[ss], np.asarray(res.head.init_offset)[ss])
    other = np.setdiff1d(np.arange(base.layout.size), ss)
    assert np.abs(w0[other] - w1[other]).max() > 0
    assert np.abs(np.asarray(base.lin1.weight) - np.asarray(res.head.lin1.weight)).max() > 0


def test_logs_have_the_reports_schema(runs):
    from reports.losses import loss_composition, read_train_log

    _, root, _, _ = runs
    rows = list(csv.DictReader(open(root / "a" / "log.csv")))
    assert {"step", "split", "term", "value", "weight"} <= set(rows[0])
    assert {r["split"] for r in rows} == {"train", "val"}
    last = [r for r in rows if r["split"] == "train" and int(r["step"]) == 4]
    total = next(float(r["value"]) for r in last if r["term"] == "total")
    parts = sum(float(r["value"]) * float(r["weight"]) for r in last if r["term"] != "total")
    assert parts == pytest.approx(total, rel=1e-4)
    comp = loss_composition(read_train_log(root / "a" / "log.jsonl"), split="val")
    assert comp["percent"].sum() == pytest.approx(100.0)


def test_loss_composition_table_from_a_real_log(runs):
    """The loss-composition table (the paper's Table 3) from a real run's log: one row per keypoint
    group and dense term with the objective's weights, values as the trainer logged them, the
    weighted rows summing to the logged total."""
    from distill.losses import loss_weights
    from reports.losses import loss_composition, loss_table, read_train_log
    from reports.render import to_markdown

    cfg, root, res, _ = runs
    comp = loss_composition(read_train_log(root / "a" / "log.csv"), split="val")
    weights = loss_weights(cfg.loss)
    assert comp["term"].tolist() == list(weights)
    assert comp["term"].tolist()[:4] == ["kpt_major", "kpt_head", "kpt_body", "kpt_face"]
    assert comp["weight"].tolist() == pytest.approx(list(weights.values()))
    assert comp["weight"].tolist()[:7] == pytest.approx([1.0, 1.0, 0.5, 0.1, 0.5, 0.5, 0.1])
    assert comp["value"].tolist() == pytest.approx([res.val_terms[k] for k in weights], rel=1e-6)
    assert comp["weighted"].sum() == pytest.approx(res.val_terms["total"], rel=1e-5)
    # keypoints dominate the published objective, as in the paper (their share there: 98 %)
    kpt = comp[comp["term"].str.startswith("kpt_")]["percent"].sum()
    assert kpt > 80.0
    assert "kpt\\_face" in to_markdown(loss_table(comp))


def test_kill_and_resume_is_bit_identical(runs):
    from distill.checkpoint import Checkpoint, latest_checkpoint

    _, root, straight, resumed = runs
    assert resumed.step == straight.step == 4
    for x, y in zip(_leaves(straight.head), _leaves(resumed.head)):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    ca, cb = Checkpoint(latest_checkpoint(root / "a")), Checkpoint(latest_checkpoint(root / "b"))
    assert len(ca._opt) == len(cb._opt) > 0
    for x, y in zip(ca._opt, cb._opt):
        assert np.array_equal(x, y)
    assert ca.loader_state == cb.loader_state
    steps_b = [int(r["step"]) for r in csv.DictReader(open(root / "b" / "log.csv")) if r["split"] == "train"]
    from distill.losses import loss_weights

    n_rows = len(loss_weights(runs[0].loss)) + 1  # every weighted term + total
    assert sorted(set(steps_b)) == [1, 2, 3, 4] and len(steps_b) == len(set(steps_b)) * n_rows


def test_strong_prior_pulls_shape_and_scale_toward_the_prior(cohort, tmp_path):
    """Trained readout (λ_ss mode): the shape/scale rows change, and under a strong λ_ss the predicted
    shape/scale coefficients (the prior term ‖shape‖² + ‖scale‖², on the validation frames) fall
    below the base head's, and far below an otherwise identical run without the prior (which the
    infant data pull the other way: measured base 6.8, λ 5 → 4.8, λ 0 → 10.8)."""
    from distill import components
    from distill.train import train

    over = dict(
        optim={"lr": 3e-3, "steps": 8, "warmup_steps": 1}, train={"train_shape_scale": True, "val_every": 8}
    )
    strong_cfg = _cfg(cohort, loss={"lambda_ss": 5.0}, **over)
    strong = train(strong_cfg, tmp_path / "strong")
    free = train(_cfg(cohort, loss={"lambda_ss": 0.0}, **over), tmp_path / "free")
    rows = list(csv.DictReader(open(tmp_path / "strong" / "log.csv")))
    start = next(
        float(r["value"]) for r in rows if r["split"] == "val" and r["step"] == "0" and r["term"] == "prior"
    )
    print("prior: base", start, "strong", strong.val_terms["prior"], "free", free.val_terms["prior"])
    assert strong.val_terms["prior"] < 0.8 * start
    assert strong.val_terms["prior"] < 0.6 * free.val_terms["prior"]
    base = components.base_head_for(strong_cfg.absolute())
    ss = _ss_rows(base.layout)
    assert np.abs(np.asarray(base.lin2.weight)[ss] - np.asarray(strong.head.lin2.weight)[ss]).max() > 0


def test_resume_without_checkpoint_is_an_input_error(cohort, tmp_path):
    from distill.train import RunPolicy, train
    from mvbench.errors import InputError

    with pytest.raises(InputError, match="nothing to resume"):
        train(_cfg(cohort), tmp_path / "empty", policy=RunPolicy(resume=True))


@pytest.mark.slow
def test_accumulation_equals_one_big_batch(cohort, tmp_path):
    """A = 2 micro-batches of B = 1 give the same update as one batch of 2 (same frames)."""
    from distill.train import train

    big = train(_cfg(cohort, optim={"batch_size": 2, "accumulation": 1}), tmp_path / "big", steps=1)
    acc = train(_cfg(cohort, optim={"batch_size": 1, "accumulation": 2}), tmp_path / "acc", steps=1)
    for x, y in zip(_leaves(big.head), _leaves(acc.head)):
        np.testing.assert_allclose(x, y, rtol=2e-4, atol=1e-6)


@pytest.mark.slow
def test_two_devices_match_one(cohort, tmp_path):
    script = textwrap.dedent(f"""
        import jax, numpy as np
        jax.config.update("jax_platforms", "cpu")
        from distill.demo import demo_config
        from distill.train import train
        cfg = demo_config({str(cohort)!r}, data={{"crop_hw": [32, 24], "mesh_spacing_mm": 30.0}},
                          optim={{"batch_size": 2, "steps": 2, "warmup_steps": 1, "lr": 1e-3}},
                          features={{"token_dim": 32, "hidden": 32}},
                          train={{"val_every": 2, "val_batches": 1, "log_every": 1, "ckpt_every": 2, "progress": False}})
        assert jax.local_device_count() == 2
        two = train(cfg, {str(tmp_path / "two")!r})
        one = train(cfg, {str(tmp_path / "one")!r}, devices=jax.local_devices()[:1])
        d = max(float(np.abs(np.asarray(a) - np.asarray(b)).max()) for a, b in
                zip(jax.tree_util.tree_leaves(two.head), jax.tree_util.tree_leaves(one.head)))
        print("MAXDIFF", d)
        assert d < 1e-5, d
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    assert "MAXDIFF" in out.stdout


@pytest.mark.slow
def test_short_run_improves_heldout_infants(tmp_path):
    """The Python API end to end (``train`` → ``checkpoint_source`` vs ``base_source``), scored here
    directly against the true world 3D (``mvbench demo`` scores through the evaluation harness; its
    per-infant margins are checked in test_demo.py): the quick demo's training (6 single-camera
    infants × 200 frames, 150 updates) on 2 held-out infants × 3 cameras — body PCK@10 against the
    teacher reference goes up and PA-MPJPE core11 against the true 3D goes down, trained vs base."""
    from distill.config import dump_config
    from distill.model_source import base_source, checkpoint_source
    from distill.train import train
    from mvbench.synth import SynthConfig, write_cohort

    cohort = tmp_path / "cohort"
    write_cohort(
        cohort,
        SynthConfig(subjects=2, train_subjects=6, frames=200, cameras=3, recordings_per_session=1, seed=0),
        overwrite=True,
    )
    cfg = demo_config(
        cohort, optim={"steps": 150}, train={"val_every": 150, "ckpt_every": 150, "progress": False}
    )
    cfg_path = tmp_path / "train.toml"
    cfg_path.write_text(dump_config(cfg.absolute()))
    train(cfg, tmp_path / "run")
    before = heldout_metrics(base_source(str(cfg_path)), cohort)
    after = heldout_metrics(checkpoint_source(tmp_path / "run"), cohort)
    print("before", before, "after", after)
    # measured 2026-12-16: PCK@10 0.048 → 0.063, PA-MPJPE 21.6 → 19.2 mm; 100 updates instead of 150
    # fail this check (measured), so it is not one that any run passes
    assert after["pck10_body"] > before["pck10_body"]
    assert after["pa_mpjpe_core11_mm"] < before["pa_mpjpe_core11_mm"]
