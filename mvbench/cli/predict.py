"""``mvbench predict COHORT --model SPEC --boxes BOXES --out-source NAME [--workers N | --scheduler ADDR]
[--device cpu|cuda[:N]|auto]``: run a 2D model over the videos (``docs/predict.md``)."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def predict(
    cohort: Path = typer.Argument(..., help="cohort directory with <recording>/videos/<camera>.mp4"),
    model: str = typer.Option(
        ...,
        "--model",
        help="onnx:PATH[:preset=NAME][:layout=L][:input=WxH]..., torch:PATH... "
        "or module:pkg.mod:factory giving a TopDownModel",
    ),
    out_source: str = typer.Option(
        ..., "--out-source", help="writes <recording>/keypoints/NAME/<camera>.npz"
    ),
    boxes: str = typer.Option(
        None,
        "--boxes",
        help="person boxes: keypoints:SOURCE | triangulated:SOURCE | "
        "detector.onnx | boxes.csv (default: the spec's boxes=, else "
        "keypoints:sapiens); several boxes per frame: every one a person",
    ),
    frames: str = typer.Option(
        "sampled", "--frames", help="sampled (frame_index % stride == 0, what evaluate scores) or all"
    ),
    stride: int = typer.Option(10, "--stride", min=1, help="sampling stride for --frames sampled"),
    force: bool = typer.Option(False, "--force", help="redo files that already exist"),
    device: str = typer.Option(
        None,
        "--device",
        help="cpu | cuda | cuda:N | auto (default: the spec's provider= / "
        "device=); the device actually used is printed",
    ),
    workers: int = typer.Option(
        None, "--workers", min=1, help="run on a local Dask cluster of N worker processes"
    ),
    scheduler: str = typer.Option(
        None, "--scheduler", help="address of an existing Dask scheduler (wins over --workers)"
    ),
    gpus_per_worker: int = typer.Option(
        0,
        "--gpus-per-worker",
        min=0,
        help="GPUs per task: local workers get CUDA_VISIBLE_DEVICES and GPU=N; with "
        "--scheduler, tasks need workers started with --resources GPU=N",
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
    wait: bool = typer.Option(
        False,
        "--wait",
        help="when another predict is writing the same --out-source of "
        "this cohort, wait for it (default: exit 2 naming it)",
    ),
) -> None:
    """Run a top-down 2D model (ONNX or torch) over every recording's videos; resumable per file."""
    import os

    # FFmpeg's own log lines ("moov atom not found") would bury the one-line error for a bad video
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from mvbench.errors import InputError
    from mvbench.models.cluster import ClusterOptions
    from mvbench.models.predict import PredictHooks, PredictOptions, predict_cohort

    if gpus_per_worker and workers is None and scheduler is None:
        raise InputError(None, "--gpus-per-worker needs --workers N or --scheduler ADDRESS")
    cluster = ClusterOptions(
        workers=None if scheduler else workers, scheduler=scheduler, gpus_per_worker=gpus_per_worker
    )
    columns = (
        TextColumn("[bold]predict"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[fps]} frames/s"),
        TextColumn("{task.fields[item]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=Console(stderr=True), disable=not progress, transient=False) as bar:
        task = bar.add_task("predict", total=None, fps="-", item="")

        def advance(n: int) -> None:
            bar.update(task, advance=n)
            speed = bar.tasks[task].speed
            bar.update(task, fps=f"{speed:.1f}" if speed else "-")

        options = PredictOptions(
            boxes=boxes, device=device, frames=frames, stride=stride, force=force, wait=wait
        )
        hooks = PredictHooks(
            on_start=lambda total: bar.update(task, total=total),
            on_frames=advance,
            on_file=lambda item: bar.update(task, item=item),
        )
        s = predict_cohort(cohort, model, out_source, options, cluster=cluster, hooks=hooks)
    for w in s.warnings:
        typer.echo(f"warning: {w}", err=True)
    where = (
        "in this process"
        if cluster.in_process
        else (f"on {scheduler}" if scheduler else f"on {workers} local worker(s)")
    )
    for used, n in sorted(s.devices.items()):
        typer.echo(f"model ran on {used} ({n} file(s), {where})")
    redone = f", {len(s.redone)} redone (model file or boxes changed)" if s.redone else ""
    typer.echo(
        f"{cohort}: {len(s.written)} file(s) written ({s.frames} frames){redone}, {len(s.kept)} kept from an "
        f"earlier run, {len(s.no_video)} camera(s) without video → keypoints/{out_source}/"
    )
    if s.failed:
        raise InputError(
            cohort,
            f"{len(s.failed)} file(s) not written, their worker died twice: "
            f"{'; '.join(s.failed)} (the others are written; run again to redo them)",
        )
