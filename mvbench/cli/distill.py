"""``mvbench distill train CONFIG.toml``: the distillation trainer (DESIGN §8)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from mvbench.cli import app

distill_app = typer.Typer(help="Render-in-the-loop distillation (train a pose head on teacher pseudo-labels).",
                          no_args_is_help=True)


@distill_app.command("train")
def train(
    config: Path = typer.Argument(..., help="trainer config TOML (every weight and threshold; see distill/config.py)"),
    out: Optional[Path] = typer.Option(None, "--out", help="run directory (default: runs/<config name>)"),
    steps: Optional[int] = typer.Option(None, "--steps", min=1, help="total optimiser updates (overrides [optim] steps)"),
    resume: bool = typer.Option(False, "--resume", help="continue from the newest checkpoint in the run directory"),
    force: bool = typer.Option(False, "--force", help="start afresh in a run directory that holds a run (its "
                                                      "checkpoints and logs are replaced once the new run starts)"),
    allow_config_change: bool = typer.Option(False, "--allow-config-change",
                                             help="with --resume: continue under CONFIG although it differs from "
                                                  "the run's (the changed keys are listed)"),
    no_progress: bool = typer.Option(False, "--no-progress", help="no progress bar"),
) -> None:
    """Train the pose head; checkpoints in OUT/checkpoints are `mvbench evaluate --model OUT` sources.

    A fresh run needs an empty or new OUT (--resume continues the run there, --force replaces it)."""
    from distill.config import load_config
    from distill.train import train as run_train

    cfg = load_config(config)
    run_dir = out if out is not None else Path("runs") / config.stem
    result = run_train(cfg, run_dir, steps=steps, resume=resume, force=force, allow_config_change=allow_config_change,
                       progress=False if no_progress else None)
    val = result.val_terms.get("total")
    typer.echo(f"distill: {result.step} steps → {result.run_dir / 'checkpoints'}"
               + (f" (val loss {val:.4g})" if val is not None else "")
               + f"; frames accepted {result.counts.get('accepted', 0)}, rejected "
               f"{sum(v for k, v in result.counts.items() if k.startswith('rejected'))}")


app.add_typer(distill_app, name="distill")
from mvbench.cli import distill_teach as _distill_teach  # noqa: E402,F401  (issue 20: `distill teach`)
