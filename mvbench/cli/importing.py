"""``mvbench import openpose|pose2sim|anipose ... --out COHORT``: other tools' projects → a cohort."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.cli import app

import_app = typer.Typer(help="Other tools' projects and 2D outputs → a cohort, every person kept (docs/import.md).",
                         no_args_is_help=True)
app.add_typer(import_app, name="import")


def _print_mapping(what: str, mapping: dict, rule: str) -> None:
    typer.echo(f"cameras matched by {rule}: " + ", ".join(f"{Path(v).name} → {k}" for k, v in mapping.items()))


@import_app.command("openpose")
def import_openpose(
    camera: list[str] = typer.Option(None, "--camera", help="NAME=JSON_DIR, repeatable (NAME: a calibration camera)"),
    cameras_from: Path = typer.Option(None, "--cameras-from", help="a folder with one *_json folder per camera"),
    calibration: Path = typer.Option(..., "--calibration", help="calibration file (anipose, Pose2Sim TOML, OpenCV YAML)"),
    layout: str = typer.Option(None, "--layout", help="keypoint layout of the JSON (body25, body25b, halpe26, "
                                                       "coco_wholebody133, coco17, or a layout TOML path) "
                                                       "[default: the --out cohort's mvbench.toml layout, else body25]"),
    out: Path = typer.Option(..., "--out", help="cohort directory (created or added to)"),
    subject: str = typer.Option(None, "--subject", help="default: the JSON folders' parent's parent folder name"),
    session: str = typer.Option(None, "--session", help="default: 'session'"),
    recording: str = typer.Option(None, "--recording", help="default: the JSON folders' parent folder name"),
    source: str = typer.Option("openpose", "--source", help="keypoint source name in the cohort"),
    fps: float = typer.Option(30.0, "--fps", help="frame rate written to session.toml"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing keypoint files"),
    wait: bool = typer.Option(False, "--wait", help="when another import is writing --out, wait for it "
                                                    "(default: exit 2 naming it)"),
) -> None:
    """OpenPose / rtmlib JSON folders (one per camera) + a calibration → a cohort recording."""
    from mvbench.camera import Rig
    from mvbench.cli._defaults import from_settings, settings_for
    from mvbench.errors import InputError
    from mvbench.interop import match_cameras
    from mvbench.interop.matching import natural_key

    layout = _layout_arg(from_settings(layout, "layout", settings_for(out), "body25"))
    rig = Rig.load(calibration)
    if camera:
        folders = {}
        for item in camera:
            name, sep, path = item.partition("=")
            if not sep or not name or not path:
                raise InputError(None, f"--camera {item!r} must be NAME=JSON_DIR")
            if name not in rig.names:
                raise InputError(calibration, f"has no camera {name!r} (given in --camera); cameras: {rig.names}")
            folders[name] = Path(path)
        rule = "--camera"
    elif cameras_from is not None:
        subdirs = sorted((p for p in Path(cameras_from).iterdir() if p.is_dir() and any(p.glob("*.json"))),
                         key=lambda p: natural_key(p.name)) if Path(cameras_from).is_dir() else []
        if not subdirs:
            raise InputError(cameras_from, "no sub-folder with .json files")
        mapping, rule = match_cameras([p.name for p in subdirs], rig.names, where=cameras_from)
        by_cam = {mapping[p.name]: p for p in subdirs}
        folders = {c: by_cam[c] for c in rig.names if c in by_cam}
    else:
        raise InputError(None, "give --camera NAME=JSON_DIR (repeatable) or --cameras-from DIR")
    _print_mapping("", folders, rule)
    base = next(iter(folders.values())).resolve().parent
    with _writing(out, "openpose", [calibration, cameras_from, *folders.values()], wait):
        _import_json(folders, layout, rig, out, subject or base.parent.name, session or "session",
                     recording or base.name, source, fps, overwrite)


def _writing(out: Path, kind: str, inputs: list, wait: bool):
    """``--out`` checked (:func:`mvbench._outputs.check_output`: not a file, writable, not an input),
    then its writer lock (:mod:`mvbench._lock`) for the block that writes the cohort."""
    from mvbench._lock import writer_lock
    from mvbench._outputs import check_output

    check_output(out, "--out", "dir", inputs=inputs)
    return writer_lock(out, f"mvbench import {kind}", wait=wait)


def _layout_arg(layout: str) -> str:
    """A layout name, or a TOML path registered now (and copied into the cohort on import)."""
    if layout.endswith(".toml"):
        from mvbench.layouts import register_layout

        return register_layout(Path(layout)).name
    from mvbench.errors import InputError
    from mvbench.layouts import LAYOUTS

    if layout not in LAYOUTS:
        raise InputError(None, f"--layout {layout!r} is unknown; known: {', '.join(sorted(LAYOUTS))}, or a .toml path")
    return layout


def _import_json(folders, layout, rig, out, subject, session, recording, source, fps, overwrite) -> None:
    from mvbench.interop import read_openpose_folder, write_imported

    sets = {}
    for cam, folder in folders.items():
        kp, stats = read_openpose_folder(folder, layout)
        typer.echo(f"{cam}: {stats.summary()}")
        sets[cam] = kp
    rec = write_imported(out, subject, session, recording, rig, fps, source, sets, overwrite=overwrite)
    typer.echo(f"→ {rec} (source {source}, layout {layout}, {len(sets)} cameras)")


@import_app.command("pose2sim")
def import_pose2sim(
    trial: Path = typer.Argument(..., help="a Pose2Sim trial, or a participant, session or batch folder (every "
                                           "trial in it)"),
    out: Path = typer.Option(..., "--out", help="cohort directory (created or added to)"),
    layout: str = typer.Option(None, "--layout", help="override Config.toml's pose_model"),
    calibration: Path = typer.Option(None, "--calibration", help="override the calibration folder's file"),
    fps: float = typer.Option(None, "--fps", help="override Config.toml's frame_rate"),
    subject: str = typer.Option(None, "--subject", help="default: the participant folder, else the session folder"),
    session: str = typer.Option(None, "--session", help="default: the session folder with participants, else "
                                                        "'session'"),
    recording: str = typer.Option(None, "--recording", help="default: the trial folder name (one trial only)"),
    source: str = typer.Option("openpose", "--source", help="keypoint source name in the cohort"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing keypoint files and videos"),
    wait: bool = typer.Option(False, "--wait", help="when another import is writing --out, wait for it "
                                                    "(default: exit 2 naming it)"),
) -> None:
    """Pose2Sim trials as laid out (session → [participant →] trial; Config.toml merged down the folders,
    the calibration folder of the session, pose-associated/ or pose/, videos/) → cohort recordings."""
    from mvbench.camera import Rig
    from mvbench.errors import InputError
    from mvbench.interop.pose2sim import copy_videos, find_trials, read_trial

    trials = find_trials(trial)
    if recording is not None and len(trials) > 1:
        raise InputError(trial, f"holds {len(trials)} trials; --recording names one trial's recording")
    if len(trials) > 1:
        typer.echo(f"{Path(trial).resolve()}: {len(trials)} trials: {', '.join(t.name for t in trials)}")
    with _writing(out, "pose2sim", [trial], wait):
        for folder in trials:
            t = read_trial(folder, layout=_layout_arg(layout) if layout else None, calibration=calibration, fps=fps)
            typer.echo(f"{t.trial}: config {', '.join(str(p) for p in t.config_files) or 'none'}; calibration "
                       f"{t.calibration}; layout {t.layout}; {t.fps:g} fps; 2D from {t.pose_dir.name}/")
            for note in t.notes:
                typer.echo(f"  note: {note}")
            _print_mapping("", t.folders, t.rule)
            rig = Rig.load(t.calibration)
            subj = subject or t.participant or t.project.name
            sess = session or (t.project.name if t.participant else "session")
            rec_name = recording or t.trial.name
            _import_json(t.folders, t.layout, rig, out, subj, sess, rec_name, source, t.fps, overwrite)
            if t.videos:
                copied = copy_videos(t.videos, Path(out) / subj / sess / rec_name, overwrite=overwrite)
                typer.echo(f"  videos: {len(copied)} of {len(t.videos)} copied"
                           + (" (the others exist; --overwrite replaces them)" if len(copied) < len(t.videos) else ""))


@import_app.command("anipose")
def import_anipose(
    project: Path = typer.Argument(..., help="an anipose project folder (config.toml, sessions with pose-2d/)"),
    out: Path = typer.Option(..., "--out", help="cohort directory (created or added to)"),
    layout_name: str = typer.Option(None, "--layout-name", help="name of the bodyparts layout (default dlc_<project>)"),
    subject: str = typer.Option(None, "--subject", help="default: the project folder name"),
    source: str = typer.Option("dlc", "--source", help="keypoint source name in the cohort"),
    fps: float = typer.Option(30.0, "--fps", help="frame rate written to session.toml"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace existing keypoint files"),
    wait: bool = typer.Option(False, "--wait", help="when another import is writing --out, wait for it "
                                                    "(default: exit 2 naming it)"),
) -> None:
    """An anipose project with DeepLabCut 2D outputs → one cohort session per anipose session."""
    import re

    from mvbench.camera import Rig
    from mvbench.interop import write_imported
    from mvbench.interop.anipose import layout_from_bodyparts, read_dlc, read_dlc_table, read_project
    from mvbench.layouts import register_layout

    cfg, trials = read_project(project)
    root = Path(project).resolve()
    first = next(iter(trials[0].files.values()))
    bps = read_dlc_table(first).bodyparts
    name = layout_name or "dlc_" + re.sub(r"[^A-Za-z0-9_]+", "_", str(cfg.get("project", root.name))).strip("_").lower()
    lay = register_layout(layout_from_bodyparts(name, bps))
    typer.echo(f"{root}: {len(trials)} trial(s); layout {lay.name} = {len(bps)} bodyparts from {first.name}")
    with _writing(out, "anipose", [project], wait):
        for t in trials:
            _print_mapping("", t.files, t.rule)
            sets = {}
            for cam, p in t.files.items():
                sets[cam], stats = read_dlc(p, lay)
                typer.echo(f"{cam}: {stats.summary()}")
            sess = t.session_dir.name if t.session_dir != root else "session"
            rec = write_imported(out, subject or root.name, sess, t.trial, Rig.load(t.calibration), fps, source, sets,
                                 overwrite=overwrite)
            typer.echo(f"→ {rec} ({len(sets)} cameras)")
