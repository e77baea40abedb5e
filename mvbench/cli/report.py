"""``mvbench report RESULTS_DIR... --baseline NAME --out DIR``: tables, tests, slope plots."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def report(
    results: list[Path] = typer.Argument(..., help="results directories, each with per_infant.csv"),
    baseline: str = typer.Option(
        None,
        "--baseline",
        help="model the others are tested against [default: mvbench.toml's baseline; required without it]",
    ),
    out: Path = typer.Option(..., "--out", help="output directory"),
    published: Path = typer.Option(None, "--published", help="TOML/CSV of published values"),
    train_log: Path = typer.Option(
        None, "--train-log", help="training log (CSV/JSONL) for the loss-composition table"
    ),
    metrics: str = typer.Option(
        None, "--metrics", help="comma-separated metric ids for the ablation and slope panels"
    ),
    reference_model: list[str] = typer.Option(
        None,
        "--reference-model",
        help="a model that is the 3D reference's own source (its teacher agreement "
        "is with itself: shown as 'reference', not ranked or tested); "
        "repeatable [default: what evaluate recorded in manifest.json]",
    ),
) -> None:
    """Write the main table, stats.csv, slope plots, ablation and loss tables, and index.md."""
    from mvbench._outputs import check_output
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.errors import InputError
    from reports.report import write_report

    check_output(out, "--out", "dir", inputs=[published, train_log])
    from mvbench._atomic import remove_stale

    remove_stale(out)  # temporaries a killed report left (their writers are gone)
    baseline = from_settings(baseline, "baseline", settings_for(results[0]))
    if baseline is None:
        raise InputError(None, "give --baseline NAME (or set baseline in the cohort's mvbench.toml)")
    ids = [m.strip() for m in metrics.split(",") if m.strip()] if metrics else None
    index = write_report(
        results,
        baseline,
        out,
        published=published,
        train_log=train_log,
        metrics=ids,
        reference_models=reference_model or None,
    )
    typer.echo(f"wrote {index}")
