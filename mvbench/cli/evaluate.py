"""``mvbench evaluate COHORT --model SPEC [--model SPEC ...] --out DIR``: score models on a cohort."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app
from mvbench.sources.base import MODEL_SPEC_HELP


@app.command()
def evaluate(
    cohort: Path = typer.Argument(..., help="cohort directory (docs/formats.md)"),
    model: list[str] = typer.Option(..., "--model", metavar="SPEC", help=f"{MODEL_SPEC_HELP}; repeatable"),
    out: Path = typer.Option(
        ..., "--out", help="output directory (tables; cache/ for the reference and results)"
    ),
    reference: str = typer.Option(
        None,
        "--reference",
        help="keypoint source triangulated into the 3D reference "
        "[default: mvbench.toml's reference, else sapiens]",
    ),
    stride: int = typer.Option(10, "--stride", min=1, help="score frames with frame_index % stride == 0"),
    workers: int = typer.Option(
        None, "--workers", min=1, help="run on a local Dask cluster of N worker processes"
    ),
    scheduler: str = typer.Option(None, "--scheduler", help="address of an existing Dask scheduler"),
    protocol_exact: bool = typer.Option(
        False, "--protocol-exact", help="the published robust triangulation (the default; overrides --refine)"
    ),
    refine: bool = typer.Option(
        False, "--refine", help="opt in to the reference's pixel refinement (adaptive σ_px)"
    ),
    min_cameras: int = typer.Option(2, "--min-cameras", min=2, help="skip sessions with fewer cameras"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
    subject: str = typer.Option(
        None,
        "--subject",
        help="with several people per camera: smallest (the infant; "
        "default) | largest | track:N | point:X,Y,Z (world mm); "
        "default: each session's [people] subject, else "
        "mvbench.toml's subject",
    ),
    allow_unusable: bool = typer.Option(
        False,
        "--allow-unusable",
        help="accept the tables when some input files or model outputs were unusable "
        "(corrupt, invalid, crashed): write them to OUT and exit 0; without it "
        "they go to OUT/partial/ and the command exits 2 (problems.csv lists "
        "the inputs either way)",
    ),
    wait: bool = typer.Option(
        False,
        "--wait",
        help="when another run is writing OUT, wait for it to finish (default: exit 2 naming it)",
    ),
) -> None:
    """Score models: multi-view consistency, same-view PCK and PA-MPJPE, per recording, per infant
    and across infants (writes per_recording.csv, per_infant.csv, summary.csv, summary.md and
    per_camera.csv: reprojection error, GC and gated detections per model × session × camera).

    Missing files and cameras are normal and scored around. An input that exists but is unusable (a
    corrupt or invalid keypoint file, a rejected model output) is left out of the tables and listed in
    problems.csv; the tables then go to OUT/partial/ (OUT's own tables stay as they were) and the exit
    code is 2, unless --allow-unusable."""
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.cli._kernels import announce_compile
    from mvbench.cli._progress import progress_for
    from mvbench.errors import InputError
    from mvbench.evaluate import EvalOptions, run_evaluation

    settings = settings_for(cohort)
    reference = from_settings(reference, "reference", settings, "sapiens")
    options = EvalOptions(
        reference=reference,
        stride=stride,
        protocol_exact=protocol_exact,
        refine=refine,
        min_cameras=min_cameras,
        subject=subject,
        default_subject=None if subject else from_settings(None, "subject", settings),
        workers=workers,
        scheduler=scheduler,
        partial_if_unusable=not allow_unusable,
        wait=wait,
    )
    ev = run_evaluation(
        cohort,
        model,
        out,
        options,
        progress=progress_for(progress, stderr=True),
        on_start=lambda: announce_compile(("triangulation", "scores")),
    )
    scored = sum(not o.skipped for o in ev.outcomes)
    tables = ev.tables_dir
    typer.echo(
        f"{tables}: {len(ev.models)} model(s) on {scored} recording(s); "
        f"{ev.n_references_built} reference(s) triangulated, {len(ev.problems)} problem(s) "
        f"(problems.csv); summary in {tables / 'summary.md'}"
    )
    if ev.n_unusable and not allow_unusable:
        raise InputError(
            tables / "problems.csv",
            f"{ev.n_unusable} input(s) unusable (corrupt or invalid file, "
            f"rejected model output): the tables without them are in {tables} "
            f"and {out}'s own tables are unchanged; fix the inputs, or pass "
            f"--allow-unusable to write the tables to {out}",
        )
