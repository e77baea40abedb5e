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
    board: str = typer.Option(..., "--board", help="charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy|:new] (squares; pattern chosen from the footage when not given) or checkerboard:COLSxROWS:SQUARE (inner corners; mm)"),
    camera: list[str] = typer.Option(..., "--camera", help="NAME=PATH (a video, an image folder or a glob; frames read "
                                                           "as shown: rotation metadata applied); repeat per camera"),
    out: Path = typer.Option(..., "--out", help="calibration TOML to write"),
    intrinsics_only: bool = typer.Option(False, "--intrinsics-only", help="calibrate each camera alone"),
    max_frames: int = typer.Option(None, "--max-frames", help="search at most N frames per camera, spread evenly"),
    world: str = typer.Option("board", "--world", help="world frame: 'board' (the board at the frame seen by most cameras, z up), 'board-at:FRAME', 'board-seen-by:N' (first frame seen by N cameras), 'camera:NAME' or 'camera0'"),
    world_frame: int = typer.Option(None, "--world-frame", help="frame whose board pose defines the world (with --world board)"),
    report: Path = typer.Option(None, "--report", help="JSON report path (default: calibration_report.json beside --out); the PNG figures go beside it"),
    no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures"),
    hold_intrinsics: bool = typer.Option(False, "--hold-intrinsics", help="keep calibrateCamera's intrinsics fixed in the bundle adjustment"),
    distortion: str = typer.Option("auto", "--distortion", help="auto | k1 | k1k2 (k1 k2 p1 p2) | k3 (k1 k2 p1 p2 k3) | rational (k1-k6 p1 p2) | fisheye (cv2.fisheye); auto: k3 with >= 12 views per camera, else k1k2"),
    accept_high_rms: bool = typer.Option(False, "--accept-high-rms", help="keep a calibration whose camera RMS exceeds --max-rms"),
    max_rms: float = typer.Option(1.5, "--max-rms", help="largest acceptable per-camera RMS reprojection error, px"),
) -> None:
    """Calibrate a camera rig from synchronised ChArUco or checkerboard footage, as printed and filmed:
    inverted prints, boards seen from behind and cameras mounted turned need no option."""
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
    from calib.api import parse_world
    from calib.intrinsics import choose_model

    parse_world(world, world_frame)  # bad arguments fail before any video is opened
    choose_model(distortion, [0])
    board_obj = parse_board(board)
    report = report if report is not None else out.parent / "calibration_report.json"
    check_output_file(out, "--out", "calibration.toml")  # ...and a bad --out before the calibration is computed
    check_output_file(report, "--report", "report.json")

    with Progress(TextColumn("detecting {task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), transient=True) as bar:
        task = bar.add_task(board_obj.spec, total=None)

        def progress(n: int, total: int) -> None:
            bar.update(task, advance=n, total=total)

        rig, rep = run_calibration(board_obj, sources, intrinsics_only=intrinsics_only, max_frames=max_frames,
                                   world=world, world_frame=world_frame, fit_intrinsics=not hold_intrinsics,
                                   progress=progress, distortion=distortion, max_rms_px=max_rms,
                                   accept_high_rms=accept_high_rms)
    figures = []
    try:
        if not no_figures:
            from calib.figures import write_figures

            figures = write_figures(rep, rig, report.parent, obj=board_obj.object_points)
        rig.save(out)
        rep.save(report)
    except OSError as exc:
        raise InputError(out, f"cannot write the calibration ({exc.strerror or exc})") from None
    typer.echo(rep.summary())
    if rep.high_rms:
        typer.echo(f"warning: RMS above {max_rms:g} px in {', '.join(rep.high_rms)} (kept: --accept-high-rms)")
    for w in rep.warnings:
        typer.echo(f"warning: {w}")
    typer.echo(f"wrote {out}, {report}" + (f" and {len(figures)} figures in {report.parent}" if figures else ""))
