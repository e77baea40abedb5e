"""``mvbench distill train CONFIG.toml`` (the distillation trainer) and ``mvbench distill
sweep CONFIG.toml`` (the shape/scale-constraint ablation, :mod:`distill.sweep`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import typer

from mvbench.cli import app

distill_app = typer.Typer(
    help="Render-in-the-loop distillation (train a pose head on teacher pseudo-labels).", no_args_is_help=True
)


@distill_app.command("train")
def train(
    config: Path = typer.Argument(
        ...,
        help="trainer config TOML (every weight and threshold; sections and defaults in distill/config_sections.py)",
    ),
    out: Optional[Path] = typer.Option(None, "--out", help="run directory (default: runs/<config name>)"),
    steps: Optional[int] = typer.Option(
        None, "--steps", min=1, help="total optimiser updates (overrides [optim] steps)"
    ),
    resume: bool = typer.Option(
        False, "--resume", help="continue from the newest checkpoint in the run directory"
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="start afresh in a run directory that holds a run (its "
        "checkpoints and logs are replaced once the new run starts)",
    ),
    allow_config_change: bool = typer.Option(
        False,
        "--allow-config-change",
        help="with --resume: continue under CONFIG although it differs from "
        "the run's (the changed keys are listed)",
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="no progress bar"),
    wait: bool = typer.Option(
        False,
        "--wait",
        help="when another run is writing the run directory, wait for it (default: exit 2 naming it)",
    ),
) -> None:
    """Train the pose head; checkpoints in OUT/checkpoints are `mvbench evaluate --model OUT` sources.

    A fresh run needs an empty or new OUT (--resume continues the run there, --force replaces it)."""
    from distill.config import load_config
    from distill.train import RunPolicy, train as run_train
    from mvbench.cli._progress import progress_for

    cfg = load_config(config)
    run_dir = out if out is not None else Path("runs") / config.stem
    policy = RunPolicy(resume=resume, force=force, allow_config_change=allow_config_change, wait=wait)
    result = run_train(
        cfg,
        run_dir,
        steps=steps,
        policy=policy,
        progress=progress_for(cfg.train.progress and not no_progress),
    )
    val = result.val_terms.get("total")
    typer.echo(
        f"distill: {result.step} steps → {result.run_dir / 'checkpoints'}"
        + (f" (val loss {val:.4g})" if val is not None else "")
        + f"; frames accepted {result.counts.get('accepted', 0)}, rejected "
        f"{sum(v for k, v in result.counts.items() if k.startswith('rejected'))}"
    )


def _floats(text: str, option: str) -> list[float]:
    from mvbench.errors import InputError

    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(None, f"{option} must be comma-separated numbers, got {text!r}") from None


@distill_app.command("sweep")
def sweep(
    config: Path = typer.Argument(..., help="trainer config TOML (its cohort, objective and schedule)"),
    lambda_ss: str = typer.Option(
        "0.05,0.005,0", "--lambda-ss", help="comma-separated λ_ss of the trained-readout runs"
    ),
    masked: bool = typer.Option(
        True, "--masked/--no-masked", help="also train the masked-readout (reported) run"
    ),
    rebalance: Optional[str] = typer.Option(
        None,
        "--rebalance",
        help="multiply w_normal, w_depth, w_silh of the trained-readout runs, e.g. "
        "26,128,100 (the paper's); 'paper' for those",
    ),
    out: Optional[Path] = typer.Option(
        None, "--out", help="sweep directory (default: runs/<config name>-sweep)"
    ),
    steps: Optional[int] = typer.Option(
        None, "--steps", min=1, help="updates per run (overrides [optim] steps)"
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="no progress bars"),
) -> None:
    """Train the masked run and one trained-readout run per λ_ss, evaluate each at its final
    checkpoint against the base head, write the ablation and loss-composition tables."""
    from distill.config import load_config
    from distill.sweep import PAPER_REBALANCE, sweep as run_sweep
    from mvbench._outputs import check_output
    from mvbench.cli._progress import progress_for
    from mvbench.errors import InputError

    cfg = load_config(config)
    factors = None
    if rebalance is not None:
        factors = (
            PAPER_REBALANCE if rebalance.strip().lower() == "paper" else _floats(rebalance, "--rebalance")
        )
    lambdas = _floats(lambda_ss, "--lambda-ss")
    if not lambdas or any(not 0 <= v < math.inf for v in lambdas):
        raise InputError(None, f"--lambda-ss must be one or more finite weights ≥ 0, got {lambda_ss!r}")
    if factors is not None and (len(factors) != 3 or any(not 0 < v < math.inf for v in factors)):
        raise InputError(
            None,
            f"--rebalance must be three finite factors > 0 (w_normal, w_depth, w_silh), got {rebalance!r}",
        )
    sweep_dir = check_output(
        out if out is not None else Path("runs") / f"{config.stem}-sweep", "--out", "dir", inputs=[config]
    )
    path = run_sweep(
        cfg,
        sweep_dir,
        lambdas,
        masked=masked,
        rebalance=factors,
        steps=steps,
        progress=progress_for(not no_progress),
        echo=typer.echo,
    )
    typer.echo(f"sweep: tables in {path}")


app.add_typer(distill_app, name="distill")
from mvbench.cli import distill_teach as _distill_teach  # noqa: E402,F401  (registers `distill teach`)
from mvbench.cli import distill_mhr as _distill_mhr  # noqa: E402,F401  (registers `distill convert-mhr`, `check-mhr`)
