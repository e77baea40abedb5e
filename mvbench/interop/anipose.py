"""An anipose project with DeepLabCut 2D outputs → what a cohort needs.

anipose's layout: ``PROJECT/config.toml`` (``[triangulation] cam_regex``, default ``-cam([A-Z])$``,
matched against file names without extension; ``nesting``) and per session
``<session>/calibration/calibration.toml`` and ``<session>/pose-2d/<trial><cam>.h5`` (or ``.csv``),
with ``nesting`` levels of session folders (0: the project itself is the session). A trial is a
file name with the camera part removed; its cameras are matched to the calibration's camera
``name``s (exactly, else by number, else by order).

DeepLabCut 2D files: a table with a three-level column header (scorer / bodyparts / coords, coords
``x, y, likelihood``) and the frame number as the row index; the likelihood is the confidence.
``.csv`` always works; ``.h5`` needs PyTables (``pip install tables``, the ``interop`` extra).
Multi-animal files (maDLC: a fourth header level ``individuals`` between scorer and bodyparts) keep
every individual (:mod:`mvbench.interop.people`; ``docs/import.md``, "Several people"): a camera
where two or more individuals are present in one frame is read in the several-people form, each
frame's individuals in header order, ``person_id`` = the individual's position in the header; at
most one per frame, the single-person form. An individual is present in a frame when one of its bodyparts has a likelihood > 0 (DLC
writes NaN for an individual it did not find). DLC's ``single`` individual holds the project's
unique bodyparts (scene landmarks, not a person): it is left out, and the import says so. Refused,
naming the file: individuals with different bodypart sets, more than 32 individuals present in a
frame.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mvbench._toml import read_toml
from mvbench.errors import InputError, brief
from mvbench.interop.matching import match_cameras, natural_key
from mvbench.interop.openpose import clean
from mvbench.interop.people import PeopleStats, slot_people
from mvbench.keypoints import KeypointSet
from mvbench.layouts import Layout

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_CAM_REGEX = "-cam([A-Z])$"


UNIQUE_INDIVIDUAL = "single"  # maDLC's individual for the project's unique (non-animal) bodyparts


@dataclasses.dataclass
class DLCTable:
    """A DeepLabCut 2D file's contents.

    Attributes:
        scorer: the network's name (the first header level).
        bodyparts: body-part names, in header order.
        individuals: individual names in header order (``[]`` for a single-animal file).
        values: ``[T, I, B, 3]`` x px, y px, likelihood (``I = 1`` for a single-animal file).
        frame_index: ``[T]`` the row index (``0 … T−1`` where DLC wrote image paths).
        left_out: the unique bodyparts of maDLC's ``single`` individual (not read).
    """

    scorer: str
    bodyparts: list[str]
    individuals: list[str]
    values: np.ndarray
    frame_index: np.ndarray
    left_out: list[str] = dataclasses.field(default_factory=list)


def _read_frame(path: Path) -> pd.DataFrame:
    import pandas as pd

    try:
        if path.suffix.lower() == ".csv":
            df = pd.read_csv(path, header=[0, 1, 2], index_col=0)
            if len(df) and str(df.index[0]).strip().lower() == "coords":  # multi-animal: a fourth header row
                df = pd.read_csv(path, header=[0, 1, 2, 3], index_col=0)
            return df
        if path.suffix.lower() in (".h5", ".hdf5"):
            try:
                import tables  # noqa: F401
            except ModuleNotFoundError:
                raise InputError(
                    path,
                    "reading DeepLabCut .h5 needs PyTables: pip install tables "
                    "(or pip install 'mvbench[interop]'), or export the .csv instead",
                ) from None
            return pd.read_hdf(path)
        raise InputError(path, "a DeepLabCut output is .csv or .h5")
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise InputError(path, f"unreadable DeepLabCut file ({brief(exc)})") from None


def _unique(names) -> list[str]:
    return list(dict.fromkeys(str(n) for n in names))


def read_dlc_table(path: str | Path) -> DLCTable:
    """The DeepLabCut table of ``path`` (``.csv``/``.h5``), single- or multi-animal.

    Raises:
        InputError: unreadable, not a DLC table, or individuals with different bodypart sets.
    """
    path = Path(path)
    df = _read_frame(path)
    cols = df.columns
    if cols.nlevels not in (3, 4) or "likelihood" not in set(cols.get_level_values(-1)):
        raise InputError(
            path,
            "not a DeepLabCut table (expected header rows scorer / bodyparts / coords with x, y, likelihood)",
        )
    scorer = str(cols.get_level_values(0)[0])
    df = df.droplevel(0, axis=1)
    left_out: list[str] = []
    if cols.nlevels == 4:
        individuals = _unique(df.columns.get_level_values(0))
        if UNIQUE_INDIVIDUAL in individuals and len(individuals) > 1:
            left_out = _unique(df[UNIQUE_INDIVIDUAL].columns.get_level_values(0))
            individuals.remove(UNIQUE_INDIVIDUAL)
        parts = {i: _unique(df[i].columns.get_level_values(0)) for i in individuals}
        bodyparts = parts[individuals[0]]
        odd = next((i for i in individuals if set(parts[i]) != set(bodyparts)), None)
        if odd is not None:
            raise InputError(
                path,
                f"individuals hold different bodyparts ({individuals[0]}: "
                f"{', '.join(bodyparts)}; {odd}: {', '.join(parts[odd])}): one bodypart "
                f"set for every individual",
            )
        keys = [(i, bp, c) for i in individuals for bp in bodyparts for c in ("x", "y", "likelihood")]
    else:
        individuals = []
        bodyparts = _unique(df.columns.get_level_values(0))
        keys = [(bp, c) for bp in bodyparts for c in ("x", "y", "likelihood")]
    try:
        values = df.reindex(columns=keys).to_numpy(dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(path, f"unreadable DeepLabCut columns ({exc})") from None
    values = values.reshape(len(df), max(len(individuals), 1), len(bodyparts), 3)
    try:
        frames = np.asarray(df.index, dtype=np.int64)
    except (TypeError, ValueError):
        frames = np.arange(len(df), dtype=np.int64)  # DLC writes image paths as the index for frame folders
    return DLCTable(scorer, bodyparts, individuals, values, frames, left_out)


def read_dlc(path: str | Path, layout: Layout) -> tuple[KeypointSet, PeopleStats]:
    """One camera's DeepLabCut output as a :class:`KeypointSet` in ``layout`` (bodyparts by name;
    bodyparts the file lacks are missing), every individual kept (see the module docstring). NaN or
    non-positive likelihood → missing.

    Returns:
        The set, and what was met (frames, several individuals, unique bodyparts left out).
    """
    table = read_dlc_table(path)
    odd = [bp for bp in table.bodyparts if bp not in layout.index]
    if odd:
        raise InputError(path, f"bodypart {odd[0]!r} is not in layout {layout.name}")
    T, n_ind = table.values.shape[:2]
    people = np.full((T, n_ind, len(layout), 3), np.nan)
    people[..., 2] = 0.0
    people[:, :, [layout.index[bp] for bp in table.bodyparts]] = table.values
    people, _ = clean(people)  # the missing-value rule of the OpenPose reader
    ids = np.broadcast_to(np.arange(n_ind, dtype=np.int64), (T, n_ind)) if table.individuals else None
    kp, stats = slot_people(people, ids, table.frame_index, layout.name, lambda t: path)
    if table.left_out:
        stats.note = f"unique bodyparts of '{UNIQUE_INDIVIDUAL}' left out ({', '.join(table.left_out)})"
    return kp, stats


def layout_from_bodyparts(name: str, bodyparts: list[str]) -> Layout:
    """A layout of DLC bodyparts: all of them body and non-facial; left/right pairs from the names."""
    return Layout(
        name,
        tuple(bodyparts),
        groups={"body": tuple(bodyparts), "nonfacial": tuple(bodyparts), "face": (), "hands": ()},
    )


@dataclasses.dataclass
class AniposeTrial:
    session_dir: Path
    trial: str
    calibration: Path
    files: dict[str, Path]  # calibration camera name -> DLC file
    rule: str


def _sessions(project: Path, nesting: int) -> list[Path]:
    level = [project]
    for _ in range(nesting):
        level = sorted(
            (d for p in level for d in p.iterdir() if d.is_dir()), key=lambda p: natural_key(p.name)
        )
    return [p for p in level if (p / "pose-2d").is_dir()]


MAX_NESTING = 8


def _config_values(cfg: dict, cfg_path: Path) -> tuple[re.Pattern, int]:
    """``(cam_regex compiled, nesting)`` of an anipose ``config.toml``, checked: ``nesting`` a whole
    number 0…8, ``[triangulation]`` a table, ``cam_regex`` a regular expression with one group."""
    tri = cfg.get("triangulation", {})
    if not isinstance(tri, dict):
        raise InputError(cfg_path, f"'triangulation' must be a table ([triangulation]), got {tri!r}")
    regex = tri.get("cam_regex", cfg.get("cam_regex", DEFAULT_CAM_REGEX))
    if not isinstance(regex, str):
        raise InputError(cfg_path, f"cam_regex must be a string such as {DEFAULT_CAM_REGEX!r}, got {regex!r}")
    try:
        cam_re = re.compile(regex)
    except re.error as exc:
        raise InputError(cfg_path, f"cam_regex {regex!r} is not a regular expression ({exc})") from None
    if cam_re.groups < 1:
        raise InputError(
            cfg_path,
            f"cam_regex {regex!r} has no group: put the camera part in parentheses, "
            f"e.g. {DEFAULT_CAM_REGEX!r}",
        )
    nesting = cfg.get("nesting", 1)
    if isinstance(nesting, bool) or not isinstance(nesting, int) or not 0 <= nesting <= MAX_NESTING:
        raise InputError(
            cfg_path,
            f"nesting must be a whole number of session folder levels (0 … {MAX_NESTING}; "
            f"0: the project is the session), got {nesting!r}",
        )
    return cam_re, nesting


def read_project(project: str | Path) -> tuple[dict, list[AniposeTrial]]:
    """Every trial of an anipose project (see the module docstring).

    Raises:
        InputError: no config.toml, no session with pose-2d/, a bad cam_regex or calibration.
    """
    from mvbench.calibfiles import read_rig

    project = Path(project).resolve()
    cfg_path = project / "config.toml"
    if not cfg_path.is_file():
        raise InputError(project, "no config.toml (not an anipose project)")
    cfg = read_toml(cfg_path, "anipose config")
    cam_re, nesting = _config_values(cfg, cfg_path)
    regex = cam_re.pattern
    sessions = _sessions(project, nesting)
    if not sessions:
        raise InputError(project, f"no session folder with pose-2d/ at nesting {nesting}")
    trials = []
    for sess in sessions:
        calib = sess / "calibration" / "calibration.toml"
        if not calib.is_file():
            calib = project / "calibration" / "calibration.toml"
        if not calib.is_file():
            raise InputError(sess / "calibration", "no calibration.toml in the session or the project")
        names = read_rig(calib).names
        groups: dict[str, dict[str, Path]] = {}
        files = sorted(
            p for p in (sess / "pose-2d").iterdir() if p.suffix.lower() in (".h5", ".csv") and p.is_file()
        )
        if not files:
            raise InputError(
                sess / "pose-2d",
                "holds no DeepLabCut output (.h5 or .csv file): run DeepLabCut's "
                "analysis (anipose analyze) first, or point at the right project",
            )
        # a .csv beside the .h5 of the same name is DLC's copy of it
        stems = {p.stem for p in files if p.suffix.lower() == ".csv"}
        files = [p for p in files if p.suffix.lower() == ".csv" or p.stem not in stems]
        for p in files:
            m = cam_re.search(p.stem)
            if m is None or not m.groups():
                raise InputError(
                    p, f"cam_regex {regex!r} of {cfg_path.name} does not find a camera in the name"
                )
            trial = (p.stem[: m.start()] + p.stem[m.end() :]).strip("-_ ") or "trial"
            groups.setdefault(trial, {})[m.group(1)] = p
        for trial in sorted(groups, key=natural_key):
            mapping, rule = match_cameras(list(groups[trial]), names, where=sess / "pose-2d")
            by_cam = {mapping[c]: p for c, p in groups[trial].items()}
            trials.append(
                AniposeTrial(sess, trial, calib, {c: by_cam[c] for c in names if c in by_cam}, rule)
            )
    return cfg, trials
