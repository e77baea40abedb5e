"""``mvbench calibrate``: board footage from every camera → calibration TOML and report."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


def check_output_file(path: Path, option: str, example: str) -> None:
    """An output path must name a file whose folder exists or can be made (checked before the work)."""
    from mvbench.errors import InputError

    if path.is_dir():
        raise InputError(path, f"{option} is a folder; give a file name, e.g. {option} {path / example}")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(path, f"{option}: {parent} is a file, not a folder")
    import os

    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(path, f"{option}: folder {parent} is not writable")


@app.command()
def calibrate(
    board: str = typer.Option(..., "--board", help="charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy] or checkerboard:COLSxROWS:SQUARE (mm)"),
    camera: list[str] = typer.Option(..., "--camera", help="NAME=PATH (a video, an image folder or a glob); repeat per camera"),
    out: Path = typer.Option(..., "--out", help="calibration TOML to write"),
    intrinsics_only: bool = typer.Option(False, "--intrinsics-only", help="calibrate each camera alone"),
    max_frames: int = typer.Option(None, "--max-frames", help="search at most N frames per camera, spread evenly"),
    world: str = typer.Option("board", "--world", help="world frame: 'board' (board at the frame seen by most cameras, z up) or 'camera0'"),
    world_frame: int = typer.Option(None, "--world-frame", help="frame whose board pose defines the world (with --world board)"),
    report: Path = typer.Option(None, "--report", help="also write a JSON report here"),
    hold_intrinsics: bool = typer.Option(False, "--hold-intrinsics", help="keep calibrateCamera's intrinsics fixed in the bundle adjustment"),
) -> None:
    """Calibrate a camera rig from synchronised ChArUco or checkerboard footage."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from calib import calibrate as run_calibration
    from calib import parse_board
    from mvbench.errors import InputError

    sources: dict[str, str] = {}
    for item in camera:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise InputError(None, f"--camera expects NAME=PATH, got {item!r}")
        if name in sources:
            raise InputError(None, f"camera {name!r} given twice")
        sources[name] = path
    if world not in ("board", "camera0"):
        raise InputError(None, f"--world must be 'board' or 'camera0', got {world!r}")
    board_obj = parse_board(board)  # a bad spec fails before any video is opened
    check_output_file(out, "--out", "calibration.toml")  # ...and a bad --out before the calibration is computed
    if report is not None:
        check_output_file(report, "--report", "report.json")

    with Progress(TextColumn("detecting {task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), transient=True) as bar:
        task = bar.add_task(board_obj.spec, total=None)

        def progress(n: int, total: int) -> None:
            bar.update(task, advance=n, total=total)

        rig, rep = run_calibration(board_obj, sources, intrinsics_only=intrinsics_only, max_frames=max_frames,
                                   world=world, world_frame=world_frame, fit_intrinsics=not hold_intrinsics,
                                   progress=progress)
    try:
        rig.save(out)
        if report is not None:
            rep.save(report)
    except OSError as exc:
        raise InputError(out, f"cannot write the calibration ({exc.strerror or exc})") from None
    typer.echo(rep.summary())
    typer.echo(f"wrote {out}" + (f" and {report}" if report else ""))
