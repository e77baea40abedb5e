"""``mvbench demo``: the whole study end to end on a synthetic cohort it writes itself
(:func:`distill.demo_pipeline.run_demo`; this module holds the options and the terminal's drawing)."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


class _DemoBars:
    """The demo's bars: its own loops (:data:`distill.demo_pipeline.OWN_TASKS`) as transient bars on
    the log's console, training's bar on stdout, the evaluation's on stderr."""

    def __init__(self, console) -> None:
        self.console = console

    def task(self, description: str, total: int, *, completed: int = 0):
        from distill.demo_pipeline import OWN_TASKS
        from mvbench.cli._progress import RichProgress

        if description in OWN_TASKS:
            bars = RichProgress(console=self.console, transient=True)
        else:
            bars = RichProgress(stderr=description == "evaluating")
        return bars.task(description, total, completed=completed)


@app.command()
def demo(
    out: Path = typer.Option(Path("mvbench-demo"), "--out", help="output folder (reused by a second run)"),
    quick: bool = typer.Option(
        False, "--quick", help="a smaller cohort and a shorter run (what the tests run)"
    ),
    seed: int = typer.Option(0, "--seed", help="random seed: the same seed gives the same numbers"),
    force: bool = typer.Option(False, "--force", help="recompute every step"),
) -> None:
    """The whole study on a synthetic cohort: calibrate, triangulate, distil, evaluate, report."""
    from distill.demo_pipeline import run_demo
    from mvbench.cli._kernels import announce_compile
    from mvbench.cli._progress import console as log_console

    console = log_console()
    run_demo(
        out,
        seed,
        quick,
        force,
        progress=_DemoBars(console),
        echo=console.print,
        heading=lambda text: console.rule(f"[bold]{text}"),
        on_compile=announce_compile,
    )
