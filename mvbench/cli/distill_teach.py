"""``mvbench distill teach COHORT --pose SPEC --depth SPEC --normals SPEC --seg SPEC --out CACHE``."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli.distill import distill_app


@distill_app.command("teach")
def teach(
    cohort: Path = typer.Argument(..., help="cohort directory with <recording>/videos/<camera>.mp4"),
    pose: str = typer.Option(..., "--pose", help="Goliath-308 pose model: onnx:PATH[:preset=sapiens-1024x768]... or torch:PATH..."),
    depth: str = typer.Option(..., "--depth", help="depth model spec (onnx:/torch:; preset=sapiens-dense-1024x768)"),
    normals: str = typer.Option(..., "--normals", help="surface-normal model spec"),
    seg: str = typer.Option(..., "--seg", help="body-part segmentation model spec (logits)"),
    out: Path = typer.Option(..., "--out", help="teacher cache directory (distill.teachers.cached schema)"),
    boxes: str = typer.Option("keypoints:sapiens", "--boxes", help="keypoints:SOURCE | detector.onnx | boxes.csv"),
    mask_exclude: str = typer.Option("", "--mask-exclude", help="segmentation class ids not counted in the infant "
                                                               "mask, comma-separated (they differ between Sapiens 1 and 2)"),
    crop: str = typer.Option("256x192", "--crop", help="label crop HxW (the trainer's crop_hw)"),
    depth_task: str = typer.Option("depth", "--depth-task", help="depth (1-channel) or pointmap (XYZ: z is used)"),
    stride: int = typer.Option(10, "--stride", min=1, help="label frames with frame_index % stride == 0"),
    force: bool = typer.Option(False, "--force", help="redo labels that exist"),
) -> None:
    """Run pose, depth, normals and segmentation on the sampled frames and write the teacher cache."""
    from distill.teach import teach_cohort
    from mvbench.errors import InputError
    from mvbench.models.boxes import resolve_boxes
    from mvbench.models.dense import load_dense
    from mvbench.models.source import load_pose_source

    try:
        h, w = (int(v) for v in crop.lower().split("x"))
        exclude = tuple(int(c) for c in mask_exclude.split(",") if c.strip())
    except ValueError:
        raise InputError(None, f"--crop must be HxW and --mask-exclude integers, got {crop!r}, {mask_exclude!r}") from None
    if depth_task not in ("depth", "pointmap"):
        raise InputError(None, f"--depth-task must be depth or pointmap, got {depth_task!r}")
    s = teach_cohort(cohort, out, load_pose_source(pose), load_dense(depth_task, depth), load_dense("normals", normals),
                     load_dense("seg", seg), resolve_boxes(boxes), crop_hw=(h, w), mask_exclude=exclude,
                     stride=stride, force=force)
    typer.echo(f"{out}: {s.written} label(s) written, {s.kept} kept, {s.no_box} frame(s) without a box, "
               f"{s.no_video} camera(s) without video")
