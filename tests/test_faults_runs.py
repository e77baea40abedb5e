"""Run folders of `mvbench distill train`: a fresh run never mixes with an old one, a failing start
changes nothing, LATEST always names an existing checkpoint, a truncated newest checkpoint falls back
to the previous one, and --resume with an edited config says which keys changed."""

from __future__ import annotations

import numpy as np
import pytest

from faults_util import cli, error_lines, hashes
from distill import checkpoint as ckpt
from distill.config import Config, dump_config


def _head(value: float):
    return {"w": np.full((3, 2), value, np.float32), "b": np.arange(2, dtype=np.float32)}


def _save(run, step, value=0.0, config_text="", keep=None):
    return ckpt.save_run_checkpoint(
        run,
        keep=keep,
        head=_head(value),
        opt_state=None,
        step=step,
        spec=ckpt.CheckpointSpec(config_text=config_text, layout_json="{}", token_dim=2, hidden=3),
    )


def _old_run(run, cfg_text="old = true\n"):
    """What an earlier, longer run leaves: config, logs and checkpoints at high step numbers."""
    run.mkdir(parents=True)
    (run / "config.toml").write_text(cfg_text)
    (run / "log.csv").write_text("step,split,term,value,weight,weighted,percent\n")
    for step in (19000, 20000):
        _save(run, step, value=float(step))


def _config_file(tmp_path, cohort="cohort", **optim):
    text = f'[data]\ncohort = "{cohort}"\n[optim]\nsteps = 10\nwarmup_steps = 1\n'
    text += "".join(f"{k} = {v!r}\n" for k, v in optim.items())
    p = tmp_path / "train.toml"
    p.write_text(text)
    return p


def test_worst_1_fresh_run_into_existing_run_is_refused(tmp_path):
    """Worst #1: a fresh run into an existing folder pruned its own new checkpoint, left LATEST
    naming a deleted file and made --model RUN score the old run."""
    run = tmp_path / "run"
    _old_run(run)
    before = hashes(run)
    code, err = cli("distill", "train", _config_file(tmp_path), "--out", run, "--no-progress")
    assert code == 2
    (line,) = error_lines(err)
    assert line.startswith(
        f"mvbench: error: {run}: is not empty (checkpoints, config.toml, log.csv; 2 checkpoint(s))"
    )
    assert "--resume" in line and "--force" in line
    assert hashes(run) == before


def test_worst_1_failing_config_never_overwrites_the_runs_config(tmp_path):
    run = tmp_path / "run"
    _old_run(run)
    before = hashes(run)
    bad = tmp_path / "bad.toml"
    bad.write_text("[optim]\nlr = -1\n")
    code, err = cli("distill", "train", bad, "--out", run, "--force", "--no-progress")
    assert code == 2 and "optim.lr must be > 0.0" in err
    # a config that parses but cannot start (no such cohort), even with --force
    code, err = cli(
        "distill", "train", _config_file(tmp_path, cohort="nowhere"), "--out", run, "--force", "--no-progress"
    )
    assert code == 2 and "cohort directory not found" in err
    assert hashes(run) == before


def test_worst_1_pruning_keeps_the_new_checkpoint_and_latest_exists(tmp_path):
    run = tmp_path / "run"
    _old_run(run)
    new = _save(run, 100, value=7.0, keep=1)  # what a second run wrote before the fix
    ckdir = run / "checkpoints"
    assert new.is_file()
    assert (ckdir / (ckdir / "LATEST").read_text().strip()) == new
    assert [p.name for p in ckpt.run_checkpoints(ckdir)] == ["step_00000100.npz"]
    got = ckpt.Checkpoint(ckpt.latest_checkpoint(run))
    assert got.step == 100 and float(got._head[1][0, 0]) == 7.0  # flatten order: b, w
    # within one history, keep = 2 keeps the two newest by step (not by name)
    for step in (200, 300, 1000):
        _save(run, step, keep=2)
    assert [p.name for p in ckpt.run_checkpoints(ckdir)] == ["step_00000300.npz", "step_00001000.npz"]


def test_truncated_newest_checkpoint_falls_back_with_a_warning(tmp_path):
    run = tmp_path / "run"
    _save(run, 10, value=1.0)
    newest = _save(run, 20, value=2.0)
    newest.write_bytes(newest.read_bytes()[:300])
    warnings = []
    path = ckpt.latest_checkpoint(run, warn=warnings.append)
    assert path.name == "step_00000010.npz" and ckpt.Checkpoint(path).step == 10
    assert len(warnings) == 1 and str(newest) in warnings[0] and "using step_00000010.npz" in warnings[0]
    with pytest.raises(Exception) as exc:  # opening the truncated file itself: one InputError line
        ckpt.Checkpoint(newest)
    assert type(exc.value).__name__ == "InputError" and "unreadable checkpoint" in str(exc.value)
    (run / "checkpoints" / "step_00000010.npz").write_bytes(b"garbage")
    with pytest.raises(Exception, match="no readable checkpoint: 2 file"):
        ckpt.latest_checkpoint(run, warn=None)


def test_resume_with_changed_config_lists_the_keys(tmp_path):
    cohort = tmp_path / "cohort"
    cohort.mkdir()
    cfg_path = _config_file(tmp_path)
    from distill.config import load_config

    stored = load_config(cfg_path).absolute()
    run = tmp_path / "run"
    _save(run, 5, config_text=dump_config(stored))
    before = hashes(run)
    edited = _config_file(tmp_path, lr=1e-3, batch_size=4)
    code, err = cli("distill", "train", edited, "--out", run, "--resume", "--no-progress")
    assert code == 2
    (line,) = error_lines(err)
    assert "--resume with a changed config (optim.lr: 2e-05 → 0.001; optim.batch_size: 2 → 4)" in line
    assert "--allow-config-change" in line
    assert hashes(run) == before
    # --steps alone may extend a run: not a config change
    from distill.train import config_changes

    assert config_changes(stored, stored.replace(optim={"steps": 99})) == []
    assert config_changes(Config(), Config().replace(loss={"w_kpt": 2.0})) == [("loss.w_kpt", 0.5, 2.0)]


def test_resume_and_force_together_is_refused(tmp_path):
    code, err = cli(
        "distill", "train", _config_file(tmp_path), "--out", tmp_path / "r", "--resume", "--force"
    )
    assert code == 2 and "give one of them" in err


def test_batch_too_large_for_memory_is_refused_early(tmp_path):
    """Worst #9: batch_size = 100000 ran 600 s with no output."""
    import time

    (tmp_path / "cohort").mkdir()
    t0 = time.perf_counter()
    code, err = cli(
        "distill",
        "train",
        _config_file(tmp_path, batch_size=100000),
        "--out",
        tmp_path / "r",
        "--no-progress",
    )
    assert code == 2
    (line,) = error_lines(err)
    assert "optim.batch_size = 100000 needs ≈" in line and "use optim.batch_size ≤" in line
    assert time.perf_counter() - t0 < 60
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_forced_rerun_and_allowed_config_change_end_to_end(tmp_path):
    """A real run: --force over an old, longer run; LATEST and `--model RUN` give the new head; then
    a resume with an edited learning rate under --allow-config-change."""
    from distill.config import load_config
    from distill.demo import demo_config
    from distill.model_source import checkpoint_source
    from distill.train import RunPolicy, train
    from mvbench.synth import SynthConfig, write_cohort

    cohort = tmp_path / "cohort"
    write_cohort(
        cohort,
        SynthConfig(subjects=1, train_subjects=3, frames=60, cameras=2, recordings_per_session=1, seed=5),
        overwrite=True,
    )
    cfg = demo_config(
        cohort,
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        optim={"batch_size": 2, "steps": 2, "warmup_steps": 1, "lr": 1e-3},
        features={"token_dim": 32, "hidden": 32},
        train={
            "val_every": 1,
            "val_batches": 1,
            "log_every": 1,
            "ckpt_every": 1,
            "progress": False,
            "keep_checkpoints": 1,
        },
    )
    run = tmp_path / "run"
    _old_run(run)
    cfg_path = tmp_path / "cfg.toml"
    cfg_path.write_text(dump_config(cfg))
    assert cli("distill", "train", cfg_path, "--out", run, "--force", "--no-progress")[0] == 0
    ckdir = run / "checkpoints"
    assert [p.name for p in ckpt.run_checkpoints(ckdir)] == ["step_00000002.npz"]
    assert (ckdir / (ckdir / "LATEST").read_text().strip()).is_file()
    assert load_config(run / "config.toml").to_dict() == cfg.absolute().to_dict()
    assert (
        checkpoint_source(run)._key == checkpoint_source(ckdir / "step_00000002.npz")._key
    )  # the head digest
    edited = tmp_path / "edited.toml"
    edited.write_text(dump_config(cfg.replace(optim={"lr": 5e-4, "steps": 3})))
    assert cli("distill", "train", edited, "--out", run, "--resume", "--no-progress")[0] == 2
    res = train(
        load_config(edited), run, policy=RunPolicy(resume=True, allow_config_change=True), progress=False
    )
    assert res.step == 3 and load_config(run / "config.toml").optim.lr == 5e-4
