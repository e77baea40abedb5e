"""``mvbench calibrate``: board footage from every camera → calibration TOML and report."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app


@app.command()
def calibrate(
    board: str = typer.Option(
        ...,
        "--board",
        help="charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy|:new] (squares; pattern chosen from the footage when not given) or checkerboard:COLSxROWS:SQUARE (inner corners; mm)",
    ),
    camera: list[str] = typer.Option(
        ...,
        "--camera",
        help="NAME=PATH (a video, an image folder or a glob; frames read "
        "as shown: rotation metadata applied); repeat per camera",
    ),
    out: Path = typer.Option(..., "--out", help="calibration TOML to write"),
    intrinsics_only: bool = typer.Option(False, "--intrinsics-only", help="calibrate each camera alone"),
    max_frames: int = typer.Option(
        None, "--max-frames", help="search at most N frames per camera, spread evenly"
    ),
    world: str = typer.Option(
        "board",
        "--world",
        help="world frame: 'board' (the board at the frame seen by most cameras, z up), 'board-at:FRAME', 'board-seen-by:N' (first frame seen by N cameras), 'camera:NAME' or 'camera0'",
    ),
    world_frame: int = typer.Option(
        None, "--world-frame", help="frame whose board pose defines the world (with --world board)"
    ),
    report: Path = typer.Option(
        None,
        "--report",
        help="JSON report path (default: calibration_report.json beside --out); the PNG figures go beside it",
    ),
    no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures"),
    hold_intrinsics: bool = typer.Option(
        False, "--hold-intrinsics", help="keep calibrateCamera's intrinsics fixed in the bundle adjustment"
    ),
    distortion: str = typer.Option(
        "auto",
        "--distortion",
        help="auto | k1 | k1k2 (k1 k2 p1 p2) | k3 (k1 k2 p1 p2 k3) | rational (k1-k6 p1 p2) | fisheye (cv2.fisheye); auto: k3 with >= 12 views per camera, else k1k2",
    ),
    accept_high_rms: bool = typer.Option(
        False, "--accept-high-rms", help="keep a calibration whose camera RMS exceeds --max-rms"
    ),
    max_rms: float = typer.Option(
        1.5, "--max-rms", help="largest acceptable per-camera RMS reprojection error, px"
    ),
) -> None:
    """Calibrate a camera rig from synchronised ChArUco or checkerboard footage, as printed and filmed:
    inverted prints, boards seen from behind and cameras mounted turned need no option."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from calib import calibrate as run_calibration
    from calib import parse_board
    from calib.write import write_calibration
    from mvbench._outputs import check_output
    from mvbench.errors import InputError
    from mvbench.validation import check_name

    sources: dict[str, str] = {}
    for item in camera:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise InputError(None, f"--camera expects NAME=PATH, got {item!r}")
        check_name("camera", name, f"--camera {item}")  # every session would refuse it later
        if name in sources:
            raise InputError(None, f"camera {name!r} given twice")
        sources[name] = path
    if max_frames is not None and max_frames < 1:
        raise InputError(None, f"--max-frames must be ≥ 1, got {max_frames}")
    if not max_rms > 0:
        raise InputError(None, f"--max-rms must be a positive RMS in px, got {max_rms:g}")
    from calib.api import CalibrationParams, parse_world
    from calib.intrinsics import choose_model

    parse_world(world, world_frame)  # bad arguments fail before any video is opened
    choose_model(distortion, [0])
    board_obj = parse_board(board)
    report = report if report is not None else out.parent / "calibration_report.json"
    inputs = [p for p in sources.values() if "*" not in p]
    check_output(out, "--out", "file", inputs=inputs)  # ...and a bad --out before the calibration is computed
    check_output(report, "--report", "file", inputs=[*inputs, out])

    with Progress(
        TextColumn("detecting {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        task = bar.add_task(board_obj.spec, total=None)

        def progress(n: int, total: int) -> None:
            bar.update(task, advance=n, total=total)

        params = CalibrationParams(
            intrinsics_only=intrinsics_only,
            world=world,
            world_frame=world_frame,
            distortion=distortion,
            fit_intrinsics=not hold_intrinsics,
            max_rms_px=max_rms,
            accept_high_rms=accept_high_rms,
        )
        rig, rep = run_calibration(board_obj, sources, params, max_frames=max_frames, progress=progress)
    figures = write_calibration(out, report, rig, rep, None if no_figures else board_obj.object_points)
    typer.echo(rep.summary())
    if rep.high_rms:
        typer.echo(
            f"warning: RMS above {max_rms:g} px in {', '.join(rep.high_rms)} (kept: --accept-high-rms)"
        )
    for w in rep.warnings:
        typer.echo(f"warning: {w}")
    typer.echo(
        f"wrote {out}, {report}" + (f" and {len(figures)} figures in {report.parent}" if figures else "")
    )
