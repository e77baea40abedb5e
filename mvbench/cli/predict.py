"""``mvbench predict COHORT --model SPEC --boxes BOXES --out-source NAME``: run a 2D model over the videos."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def predict(
    cohort: Path = typer.Argument(..., help="cohort directory (DESIGN §4) with <recording>/videos/<camera>.mp4"),
    model: str = typer.Option(..., "--model", help="onnx:PATH[:preset=NAME][:layout=L][:input=WxH]..., torch:PATH... "
                                                    "or module:pkg.mod:factory giving a TopDownModel"),
    out_source: str = typer.Option(..., "--out-source", help="writes <recording>/keypoints/NAME/<camera>.npz"),
    boxes: str = typer.Option(None, "--boxes", help="person boxes: keypoints:SOURCE | detector.onnx | boxes.csv "
                                                    "(default: the spec's boxes=, else keypoints:sapiens)"),
    frames: str = typer.Option("sampled", "--frames", help="sampled (frame_index % stride == 0, what evaluate scores) or all"),
    stride: int = typer.Option(10, "--stride", min=1, help="sampling stride for --frames sampled"),
    force: bool = typer.Option(False, "--force", help="redo files that already exist"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
) -> None:
    """Run a top-down 2D model (ONNX or torch) over every recording's videos; resumable per file."""
    import os

    # FFmpeg's own log lines ("moov atom not found") would bury the one-line error for a bad video
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from mvbench.models.boxes import resolve_boxes
    from mvbench.models.predict import predict_cohort
    from mvbench.models.source import load_pose_source

    if model.startswith(("onnx:", "torch:")):
        m = load_pose_source(model, boxes=resolve_boxes(boxes) if boxes else None)
    else:  # a lab's factory (module:…) returning a TopDownModel, e.g. examples/torch_plugin.py
        from mvbench.errors import InputError
        from mvbench.sources import resolve

        source = resolve(model)
        m = getattr(source, "inner", source)
        if not callable(getattr(m, "run_video", None)):
            raise InputError(None, f"--model {model!r}: predict runs onnx:, torch: or a module: factory that "
                                   f"returns a mvbench.models.TopDownModel")
        if boxes:
            m.boxes = resolve_boxes(boxes)
        m.spec = m.spec or model
    columns = (TextColumn("[bold]predict"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]} frames/s"), TextColumn("{task.fields[item]}"), TimeElapsedColumn())
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task("predict", total=None, fps="-", item="")

        def advance(n: int) -> None:
            bar.update(task, advance=n)
            speed = bar.tasks[task].speed
            bar.update(task, fps=f"{speed:.1f}" if speed else "-")

        s = predict_cohort(cohort, m, out_source, frames=frames, stride=stride, force=force,
                           on_start=lambda total: bar.update(task, total=total), on_frames=advance,
                           on_file=lambda item: bar.update(task, item=item))
    typer.echo(f"{cohort}: {len(s.written)} file(s) written ({s.frames} frames), {len(s.kept)} kept from an "
               f"earlier run, {len(s.no_video)} camera(s) without video → keypoints/{out_source}/")
