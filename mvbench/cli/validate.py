"""``mvbench validate COHORT``: check a cohort's files, one line per problem."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def validate(
    cohort: Path = typer.Argument(..., help="cohort directory"),
    source: list[str] = typer.Option(None, "--source", help="only check these keypoint sources"),
) -> None:
    """Validate a cohort: calibration files, keypoint files per camera, layouts, frame indices."""
    from mvbench._text import count
    from mvbench.cohort import load_cohort, validate_cohort
    from mvbench.errors import InputError

    from mvbench.image_checks import image_warnings

    problems = []
    c = load_cohort(cohort, tree_problems=problems)
    problems += validate_cohort(c, sources=source or None)
    for p in problems:
        typer.echo(str(p), err=True)
    warnings = image_warnings(c, sources=source or None)
    for w in warnings:
        typer.echo(f"warning: {w}", err=True)
    if problems:
        raise InputError(cohort, f"{len(problems)} problem(s) found")
    counts = ", ".join(
        count(n, noun)
        for n, noun in (
            (len(c.subjects), "subject"),
            (len(c.sessions), "session"),
            (len(c.recordings), "recording"),
        )
    )
    typer.echo(f"{cohort}: {counts}, OK" + (f" ({count(len(warnings), 'warning')})" if warnings else ""))
