"""``mvbench distill teach COHORT --pose SPEC --depth SPEC --normals SPEC --seg SPEC --out CACHE
[--workers N | --scheduler ADDR] [--device cpu|cuda[:N]|auto]``."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli.distill import distill_app


@distill_app.command("teach")
def teach(
    cohort: Path = typer.Argument(..., help="cohort directory with <recording>/videos/<camera>.mp4"),
    pose: str = typer.Option(
        ..., "--pose", help="Goliath-308 pose model: onnx:PATH[:preset=sapiens-1024x768]... or torch:PATH..."
    ),
    depth: str = typer.Option(
        ..., "--depth", help="depth model spec (onnx:/torch:; preset=sapiens-dense-1024x768)"
    ),
    normals: str = typer.Option(..., "--normals", help="surface-normal model spec"),
    seg: str = typer.Option(..., "--seg", help="body-part segmentation model spec (logits)"),
    out: Path = typer.Option(..., "--out", help="teacher cache directory (distill.teachers.cached schema)"),
    boxes: str = typer.Option(
        "keypoints:sapiens",
        "--boxes",
        help="one person per frame: keypoints:SOURCE | triangulated:SOURCE | boxes.csv",
    ),
    mask_exclude: str = typer.Option(
        "",
        "--mask-exclude",
        help="segmentation class ids not counted in the infant "
        "mask, comma-separated (they differ between Sapiens 1 and 2)",
    ),
    crop: str = typer.Option("256x192", "--crop", help="label crop HxW (the trainer's crop_hw)"),
    depth_task: str = typer.Option(
        "depth", "--depth-task", help="depth (1-channel) or pointmap (XYZ: z is used)"
    ),
    stride: int = typer.Option(10, "--stride", min=1, help="label frames with frame_index % stride == 0"),
    force: bool = typer.Option(False, "--force", help="redo labels that exist"),
    device: str = typer.Option(
        None, "--device", help="cpu | cuda | cuda:N | auto (default: each spec's own)"
    ),
    workers: int = typer.Option(
        None, "--workers", min=1, help="run on a local Dask cluster of N worker processes"
    ),
    scheduler: str = typer.Option(
        None, "--scheduler", help="address of an existing Dask scheduler (wins over --workers)"
    ),
    gpus_per_worker: int = typer.Option(
        0, "--gpus-per-worker", min=0, help="GPUs per task (as mvbench predict)"
    ),
) -> None:
    """Run pose, depth, normals and segmentation on the sampled frames and write the teacher cache."""
    from distill.teach import TeachModels, TeachSettings, teach_cohort
    from mvbench.errors import InputError
    from mvbench.models.cluster import ClusterOptions

    try:
        h, w = (int(v) for v in crop.lower().split("x"))
        exclude = tuple(int(c) for c in mask_exclude.split(",") if c.strip())
    except ValueError:
        raise InputError(
            None, f"--crop must be HxW and --mask-exclude integers, got {crop!r}, {mask_exclude!r}"
        ) from None
    if h < 8 or w < 8:
        raise InputError(None, f"--crop must be at least 8x8 px, got {crop!r}")
    if any(c < 0 for c in exclude):
        raise InputError(None, f"--mask-exclude holds class ids ≥ 0, got {mask_exclude!r}")
    if gpus_per_worker and workers is None and scheduler is None:
        raise InputError(None, "--gpus-per-worker needs --workers N or --scheduler ADDRESS")
    cluster = ClusterOptions(
        workers=None if scheduler else workers, scheduler=scheduler, gpus_per_worker=gpus_per_worker
    )
    settings = TeachSettings(crop_hw=(h, w), mask_exclude=exclude, stride=stride, force=force)
    s = teach_cohort(
        cohort,
        out,
        TeachModels(pose, depth, normals, seg, depth_task),
        boxes,
        settings=settings,
        device=device,
        cluster=cluster,
    )
    for w in s.warnings:
        typer.echo(f"warning: {w}", err=True)
    for used, n in sorted(s.devices.items()):
        typer.echo(f"pose model ran on {used} ({n} video(s))")
    redone = f" ({s.redone} camera(s) labelled afresh: models or boxes changed)" if s.redone else ""
    typer.echo(
        f"{out}: {s.written} label(s) written{redone}, {s.kept} kept, {s.no_box} frame(s) without a box, "
        f"{s.no_video} camera(s) without video"
    )
    if s.failed:
        raise InputError(
            cohort, f"{len(s.failed)} video(s) not labelled, their worker died twice: {'; '.join(s.failed)}"
        )
