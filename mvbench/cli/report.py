"""``mvbench report RESULTS_DIR... --baseline NAME --out DIR``: tables, tests, slope plots."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def report(
    results: list[Path] = typer.Argument(..., help="results directories, each with per_infant.csv"),
    baseline: str = typer.Option(..., "--baseline", help="model the others are tested against"),
    out: Path = typer.Option(..., "--out", help="output directory"),
    published: Path = typer.Option(None, "--published", help="TOML/CSV of published values"),
    train_log: Path = typer.Option(
        None, "--train-log", help="training log (CSV/JSONL) for the loss-composition table"),
    metrics: str = typer.Option(
        None, "--metrics", help="comma-separated metric ids for the ablation and slope panels"),
) -> None:
    """Write the main table, stats.csv, slope plots, ablation and loss tables, and index.md."""
    from reports.report import write_report

    ids = [m.strip() for m in metrics.split(",") if m.strip()] if metrics else None
    index = write_report(results, baseline, out, published=published, train_log=train_log,
                         metrics=ids)
    typer.echo(f"wrote {index}")
