"""``mvbench import openpose|pose2sim|anipose ... --out COHORT``: other tools' projects → a cohort."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app

import_app = typer.Typer(
    help="Other tools' projects and 2D outputs → a cohort, every person kept (docs/import.md).",
    no_args_is_help=True,
)
app.add_typer(import_app, name="import")


@import_app.command("openpose")
def import_openpose(
    camera: list[str] = typer.Option(
        None, "--camera", help="NAME=JSON_DIR, repeatable (NAME: a calibration camera)"
    ),
    cameras_from: Path = typer.Option(
        None, "--cameras-from", help="a folder with one *_json folder per camera"
    ),
    calibration: Path = typer.Option(
        ..., "--calibration", help="calibration file (anipose, Pose2Sim TOML, OpenCV YAML)"
    ),
    layout: str = typer.Option(
        None,
        "--layout",
        help="keypoint layout of the JSON (body25, body25b, halpe26, "
        "coco_wholebody133, coco17, or a layout TOML path) "
        "[default: the --out cohort's mvbench.toml layout, else body25]",
    ),
    out: Path = typer.Option(..., "--out", help="cohort directory (created or added to)"),
    subject: str = typer.Option(
        None, "--subject", help="default: the JSON folders' parent's parent folder name"
    ),
    session: str = typer.Option(None, "--session", help="default: 'session'"),
    recording: str = typer.Option(None, "--recording", help="default: the JSON folders' parent folder name"),
    source: str = typer.Option("openpose", "--source", help="keypoint source name in the cohort"),
    fps: float = typer.Option(30.0, "--fps", help="frame rate written to session.toml"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing keypoint files"),
    wait: bool = typer.Option(
        False, "--wait", help="when another import is writing --out, wait for it (default: exit 2 naming it)"
    ),
) -> None:
    """OpenPose / rtmlib JSON folders (one per camera) + a calibration → a cohort recording."""
    from mvbench.calibfiles import read_rig
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.errors import InputError
    from mvbench.interop.importing import (
        ImportTarget,
        camera_folders,
        import_json,
        known_layout,
        mapping_line,
    )

    layout = known_layout(from_settings(layout, "layout", settings_for(out), "body25"))
    rig = read_rig(calibration)
    if camera:
        folders = {}
        for item in camera:
            name, sep, path = item.partition("=")
            if not sep or not name or not path:
                raise InputError(None, f"--camera {item!r} must be NAME=JSON_DIR")
            if name not in rig.names:
                raise InputError(
                    calibration, f"has no camera {name!r} (given in --camera); cameras: {rig.names}"
                )
            folders[name] = Path(path)
        rule = "--camera"
    elif cameras_from is not None:
        folders, rule = camera_folders(cameras_from, rig.names)
    else:
        raise InputError(None, "give --camera NAME=JSON_DIR (repeatable) or --cameras-from DIR")
    typer.echo(mapping_line(folders, rule))
    base = next(iter(folders.values())).resolve().parent
    with _writing(out, "openpose", [calibration, cameras_from, *folders.values()], wait):
        import_json(
            folders,
            layout,
            rig,
            ImportTarget(out, source, fps, overwrite),
            (subject or base.parent.name, session or "session", recording or base.name),
            typer.echo,
        )


def _writing(out: Path, kind: str, inputs: list, wait: bool):
    """``--out`` checked (:func:`mvbench._outputs.check_output`: not a file, writable, not an input),
    then its writer lock (:mod:`mvbench._lock`) for the block that writes the cohort."""
    from mvbench._lock import writer_lock
    from mvbench._outputs import check_output

    check_output(out, "--out", "dir", inputs=inputs)
    return writer_lock(out, f"mvbench import {kind}", wait=wait)


@import_app.command("pose2sim")
def import_pose2sim(
    trial: Path = typer.Argument(
        ..., help="a Pose2Sim trial, or a participant, session or batch folder (every trial in it)"
    ),
    out: Path = typer.Option(..., "--out", help="cohort directory (created or added to)"),
    layout: str = typer.Option(None, "--layout", help="override Config.toml's pose_model"),
    calibration: Path = typer.Option(None, "--calibration", help="override the calibration folder's file"),
    fps: float = typer.Option(None, "--fps", help="override Config.toml's frame_rate"),
    subject: str = typer.Option(
        None, "--subject", help="default: the participant folder, else the session folder"
    ),
    session: str = typer.Option(
        None, "--session", help="default: the session folder with participants, else 'session'"
    ),
    recording: str = typer.Option(
        None, "--recording", help="default: the trial folder name (one trial only)"
    ),
    source: str = typer.Option("openpose", "--source", help="keypoint source name in the cohort"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing keypoint files and videos"),
    wait: bool = typer.Option(
        False, "--wait", help="when another import is writing --out, wait for it (default: exit 2 naming it)"
    ),
) -> None:
    """Pose2Sim trials as laid out (session → [participant →] trial; Config.toml merged down the folders,
    the calibration folder of the session, pose-associated/ or pose/, videos/) → cohort recordings."""
    from mvbench.errors import InputError
    from mvbench.interop.importing import ImportTarget, import_pose2sim_trial, known_layout
    from mvbench.interop.pose2sim import find_trials

    trials = find_trials(trial)
    if recording is not None and len(trials) > 1:
        raise InputError(trial, f"holds {len(trials)} trials; --recording names one trial's recording")
    if len(trials) > 1:
        typer.echo(f"{Path(trial).resolve()}: {len(trials)} trials: {', '.join(t.name for t in trials)}")
    with _writing(out, "pose2sim", [trial], wait):
        for folder in trials:
            import_pose2sim_trial(
                folder,
                ImportTarget(out, source, fps, overwrite),
                (subject, session, recording),
                known_layout(layout) if layout else None,
                calibration,
                typer.echo,
            )


from mvbench.cli import importing_anipose as _importing_anipose  # noqa: E402,F401  (registers `import anipose`)
