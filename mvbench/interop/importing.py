"""The import workflows of ``mvbench import``: other tools' folders read and written into a cohort
recording, each step's summary line passed to ``echo`` (``docs/import.md``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from mvbench.errors import InputError
from mvbench.interop.cohort_writer import ImportTarget as ImportTarget

if TYPE_CHECKING:
    from mvbench.camera import Rig


def _quiet(line: str) -> None:
    pass


def known_layout(layout: str) -> str:
    """A layout name, or a TOML path registered now (and copied into the cohort on import).

    Raises:
        InputError: neither a known layout nor a ``.toml`` path.
    """
    if layout.endswith(".toml"):
        from mvbench.layouts import register_layout

        return register_layout(Path(layout)).name
    from mvbench.layouts import LAYOUTS

    if layout not in LAYOUTS:
        raise InputError(
            None, f"--layout {layout!r} is unknown; known: {', '.join(sorted(LAYOUTS))}, or a .toml path"
        )
    return layout


def camera_folders(folder: str | Path, calibration_names: list[str]) -> tuple[dict[str, Path], str]:
    """``({calibration camera: JSON folder}, rule)``: the sub-folders of ``folder`` holding ``.json``
    files, matched to the calibration's cameras (:func:`mvbench.interop.match_cameras`), in the
    calibration's order.

    Raises:
        InputError: no sub-folder with ``.json`` files; the names do not match.
    """
    from mvbench.interop.matching import match_cameras, natural_key

    folder = Path(folder)
    subdirs = (
        sorted(
            (p for p in folder.iterdir() if p.is_dir() and any(p.glob("*.json"))),
            key=lambda p: natural_key(p.name),
        )
        if folder.is_dir()
        else []
    )
    if not subdirs:
        raise InputError(folder, "no sub-folder with .json files")
    mapping, rule = match_cameras([p.name for p in subdirs], calibration_names, where=folder)
    by_cam = {mapping[p.name]: p for p in subdirs}
    return {c: by_cam[c] for c in calibration_names if c in by_cam}, rule


def mapping_line(mapping: Mapping[str, str | Path], rule: str) -> str:
    """How the cameras were matched: ``cameras matched by RULE: folder → camera, ...``."""
    return f"cameras matched by {rule}: " + ", ".join(f"{Path(v).name} → {k}" for k, v in mapping.items())


def import_json(
    folders: Mapping[str, Path],
    layout: str,
    rig: Rig,
    target: ImportTarget,
    names: tuple[str, str, str],
    echo: Callable[[str], None] = _quiet,
) -> Path:
    """OpenPose-style JSON folders (``{calibration camera: folder}``) in ``layout`` → the recording
    ``names`` (subject, session, recording) of ``target``'s cohort; a line per camera read and
    one for the recording written go to ``echo``.

    Returns:
        The recording folder.
    """
    from mvbench.interop import read_openpose_folder, write_imported

    sets = {}
    for cam, folder in folders.items():
        kp, stats = read_openpose_folder(folder, layout)
        echo(f"{cam}: {stats.summary()}")
        sets[cam] = kp
    rec = write_imported(target, *names, rig, sets)
    echo(f"→ {rec} (source {target.source}, layout {layout}, {len(sets)} cameras)")
    return rec


def import_pose2sim_trial(
    folder: Path,
    target: ImportTarget,
    names: tuple[str | None, str | None, str | None],
    layout: str | None = None,
    calibration: Path | None = None,
    echo: Callable[[str], None] = _quiet,
) -> Path:
    """One Pose2Sim trial → a cohort recording: its 2D, and its videos when it has them.

    Args:
        folder: the trial folder.
        target: where it goes; ``target.fps`` None: Config.toml's ``frame_rate``.
        names: subject, session and recording, each None for the trial's own (the participant
            folder else the session folder; the session folder with participants else
            ``session``; the trial folder).
        layout, calibration: override Config.toml's pose model and the calibration folder's file.
        echo: receives the trial's summary, its notes and what was written.

    Returns:
        The recording folder.
    """
    from mvbench.calibfiles import read_rig
    from mvbench.interop.pose2sim import copy_videos, read_trial

    t = read_trial(folder, layout=layout, calibration=calibration, fps=target.fps)
    echo(
        f"{t.trial}: config {', '.join(str(p) for p in t.config_files) or 'none'}; calibration "
        f"{t.calibration}; layout {t.layout}; {t.fps:g} fps; 2D from {t.pose_dir.name}/"
    )
    for note in t.notes:
        echo(f"  note: {note}")
    echo(mapping_line(t.folders, t.rule))
    subject, session, recording = names
    subj = subject or t.participant or t.project.name
    sess = session or (t.project.name if t.participant else "session")
    rec_name = recording or t.trial.name
    rec = import_json(
        t.folders,
        t.layout,
        read_rig(t.calibration),
        dataclasses.replace(target, fps=t.fps),
        (subj, sess, rec_name),
        echo,
    )
    if t.videos:
        copied = copy_videos(t.videos, Path(target.out) / subj / sess / rec_name, overwrite=target.overwrite)
        echo(
            f"  videos: {len(copied)} of {len(t.videos)} copied"
            + (" (the others exist; --overwrite replaces them)" if len(copied) < len(t.videos) else "")
        )
    return rec


@dataclasses.dataclass(frozen=True)
class AniposeProject:
    """An anipose project read for import: its folder (``root``), its trials
    (:class:`mvbench.interop.anipose.AniposeTrial`) and the layout of its DLC files' bodyparts."""

    root: Path
    trials: list
    layout: object


def read_anipose_project(
    project: str | Path, layout_name: str | None = None, echo: Callable[[str], None] = _quiet
) -> AniposeProject:
    """An anipose project with DeepLabCut 2D outputs, its bodyparts registered as the layout
    ``layout_name`` (default ``dlc_<project>``); a summary line goes to ``echo``."""
    import re

    from mvbench.interop.anipose import layout_from_bodyparts, read_dlc_table, read_project
    from mvbench.layouts import register_layout

    cfg, trials = read_project(project)
    root = Path(project).resolve()
    first = next(iter(trials[0].files.values()))
    bps = read_dlc_table(first).bodyparts
    name = (
        layout_name
        or "dlc_" + re.sub(r"[^A-Za-z0-9_]+", "_", str(cfg.get("project", root.name))).strip("_").lower()
    )
    lay = register_layout(layout_from_bodyparts(name, bps))
    echo(f"{root}: {len(trials)} trial(s); layout {lay.name} = {len(bps)} bodyparts from {first.name}")
    return AniposeProject(root, trials, lay)


def import_anipose_trials(
    project: AniposeProject,
    target: ImportTarget,
    subject: str | None = None,
    echo: Callable[[str], None] = _quiet,
) -> list[Path]:
    """Each trial of ``project`` → a cohort recording, one cohort session per anipose session,
    under ``subject`` (default: the project folder's name); lines go to ``echo``.

    Returns:
        The recording folders.
    """
    from mvbench.calibfiles import read_rig
    from mvbench.interop import write_imported
    from mvbench.interop.anipose import read_dlc

    recs = []
    for t in project.trials:
        echo(mapping_line(t.files, t.rule))
        sets = {}
        for cam, p in t.files.items():
            sets[cam], stats = read_dlc(p, project.layout)
            echo(f"{cam}: {stats.summary()}")
        sess = t.session_dir.name if t.session_dir != project.root else "session"
        recs.append(
            write_imported(target, subject or project.root.name, sess, t.trial, read_rig(t.calibration), sets)
        )
        echo(f"→ {recs[-1]} ({len(sets)} cameras)")
    return recs
