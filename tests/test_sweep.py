"""`mvbench distill sweep`: the ablation's runs, each evaluated at its final checkpoint, and the
ablation and loss-composition tables from the runs' own logs."""

from __future__ import annotations

import csv

import pandas as pd
import pytest

from distill.sweep import plan_runs
from mvbench.errors import InputError


def test_plan_orders_runs_by_decreasing_constraint():
    runs = plan_runs([0, 0.05, 0.005], masked=True, rebalance=(26, 128, 100))
    assert [r.name for r in runs] == ["masked", "lambda_0.05", "lambda_0.005", "lambda_0"]
    assert [r.train_shape_scale for r in runs] == [False, True, True, True]
    assert [r.rebalanced for r in runs] == [False, True, True, True]
    assert [r.name for r in plan_runs([0.05], masked=False)] == ["lambda_0.05"]
    with pytest.raises(InputError):
        plan_runs([], masked=False)
    with pytest.raises(InputError):
        plan_runs([-1.0])


@pytest.mark.slow
def test_sweep_end_to_end(tmp_path, capsys):
    from distill.checkpoint import Checkpoint, latest_checkpoint
    from distill.config import config_from_text, dump_config
    from distill.demo import demo_config
    from mvbench.cli import main
    from mvbench.synth import SynthConfig, write_cohort

    cohort = tmp_path / "cohort"
    write_cohort(
        cohort,
        SynthConfig(subjects=2, train_subjects=4, frames=60, cameras=3, recordings_per_session=1, seed=3),
        overwrite=True,
    )
    cfg = demo_config(
        cohort,
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        optim={"batch_size": 2, "steps": 3, "warmup_steps": 1, "lr": 1e-3},
        features={"token_dim": 32, "hidden": 32},
        train={"val_every": 3, "val_batches": 1, "log_every": 1, "ckpt_every": 2, "progress": False},
    )
    path = tmp_path / "tiny.toml"
    path.write_text(dump_config(cfg.absolute()))
    out = tmp_path / "sweep"
    assert (
        main(
            [
                "distill",
                "sweep",
                str(path),
                "--lambda-ss",
                "0.05,0",
                "--rebalance",
                "2,4,8",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    runs = ["masked", "lambda_0.05", "lambda_0"]
    for name in runs:  # every run trained to its last step; the evaluated checkpoint is that one
        ck = Checkpoint(latest_checkpoint(out / "runs" / name))
        assert ck.step == 3
        c = config_from_text(ck.config_text)
        assert c.train.train_shape_scale == (name != "masked")
        assert (c.loss.w_normal, c.loss.w_depth, c.loss.w_silh) == (
            (0.5, 0.5, 0.1) if name == "masked" else (1.0, 2.0, 0.8)
        )
        assert c.loss.lambda_ss == {"masked": 0.0, "lambda_0.05": 0.05, "lambda_0": 0.0}[name]
    per_infant = pd.read_csv(out / "eval" / "per_infant.csv")
    assert set(per_infant.model) == {"base", *runs}
    abl = (out / "report" / "ablation.md").read_text()
    assert all(f"| {n.replace('_', chr(92) + '_')}" in abl for n in runs) and "| base" in abl
    # every run's loss table holds its own log's last validation rows
    for name in runs:
        rows = [r for r in csv.DictReader(open(out / "runs" / name / "log.csv")) if r["split"] == "val"]
        last = max(int(r["step"]) for r in rows)
        logged = {
            r["term"]: float(r["value"]) for r in rows if int(r["step"]) == last and r["term"] != "total"
        }
        table = pd.read_csv(out / "report" / f"losses_{name}.csv")
        assert table["term"].tolist() == list(logged)
        assert table["value"].tolist() == pytest.approx(list(logged.values()), rel=1e-6)
        assert table["percent"].sum() == pytest.approx(100.0)
    text = (out / "sweep.md").read_text()
    assert "## Ablation" in text and "### lambda_0.05" in text and "1, 2, 0.8" in text
    # a second call reuses the finished runs
    assert (
        main(
            [
                "distill",
                "sweep",
                str(path),
                "--lambda-ss",
                "0.05,0",
                "--rebalance",
                "2,4,8",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert capsys.readouterr().out.count("finished earlier, reused") == 3


BAD_OPTIONS = [
    (["--lambda-ss", ""], "--lambda-ss must be one or more finite weights ≥ 0, got ''"),
    (["--lambda-ss", "0.05,-1"], "--lambda-ss must be one or more finite weights ≥ 0, got '0.05,-1'"),
    (["--lambda-ss", "0.05,nan"], "--lambda-ss must be one or more finite weights ≥ 0, got '0.05,nan'"),
    (["--lambda-ss", "inf"], "--lambda-ss must be one or more finite weights ≥ 0, got 'inf'"),
    (["--lambda-ss", "0.05,a"], "--lambda-ss must be comma-separated numbers, got '0.05,a'"),
    (
        ["--rebalance", "2,4"],
        "--rebalance must be three finite factors > 0 (w_normal, w_depth, w_silh), got '2,4'",
    ),
    (
        ["--rebalance", "2,0,8"],
        "--rebalance must be three finite factors > 0 (w_normal, w_depth, w_silh), got '2,0,8'",
    ),
    (
        ["--rebalance", "2,inf,8"],
        "--rebalance must be three finite factors > 0 (w_normal, w_depth, w_silh), got '2,inf,8'",
    ),
    (["--rebalance", "papers"], "--rebalance must be comma-separated numbers, got 'papers'"),
]


@pytest.mark.parametrize("args, message", BAD_OPTIONS, ids=[" ".join(a) or "empty" for a, _ in BAD_OPTIONS])
def test_sweep_options_are_checked_before_any_work(tmp_path, args, message):
    """Bad --lambda-ss / --rebalance values exit 2 with one line naming the option; nothing is created."""
    from faults_util import cli, error_lines

    from distill.config import dump_config
    from distill.demo import demo_config

    path = tmp_path / "tiny.toml"
    path.write_text(dump_config(demo_config(tmp_path / "cohort").absolute()))
    before = sorted(tmp_path.rglob("*"))
    code, err = cli("distill", "sweep", path, *args, "--out", tmp_path / "sweep", "--no-progress")
    assert code == 2, err
    assert error_lines(err) == [f"mvbench: error: {message}"]
    assert sorted(tmp_path.rglob("*")) == before
