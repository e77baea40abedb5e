"""``mvbench import anipose PROJECT --out COHORT``: an anipose project with DeepLabCut 2D outputs."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli.importing import _writing, import_app


@import_app.command("anipose")
def import_anipose(
    project: Path = typer.Argument(
        ..., help="an anipose project folder (config.toml, sessions with pose-2d/)"
    ),
    out: Path = typer.Option(..., "--out", help="cohort directory (created or added to)"),
    layout_name: str = typer.Option(
        None, "--layout-name", help="name of the bodyparts layout (default dlc_<project>)"
    ),
    subject: str = typer.Option(None, "--subject", help="default: the project folder name"),
    source: str = typer.Option("dlc", "--source", help="keypoint source name in the cohort"),
    fps: float = typer.Option(30.0, "--fps", help="frame rate written to session.toml"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing keypoint files"),
    wait: bool = typer.Option(
        False, "--wait", help="when another import is writing --out, wait for it (default: exit 2 naming it)"
    ),
) -> None:
    """An anipose project with DeepLabCut 2D outputs → one cohort session per anipose session."""
    from mvbench.interop.importing import ImportTarget, import_anipose_trials, read_anipose_project

    read = read_anipose_project(project, layout_name, typer.echo)
    with _writing(out, "anipose", [project], wait):
        import_anipose_trials(read, ImportTarget(out, source, fps, overwrite), subject, typer.echo)
