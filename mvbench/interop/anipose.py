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
Multi-animal files (a fourth ``individuals`` level) keep the individual with the highest mean
likelihood over the file.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mvbench.calibfiles._toml import load_toml
from mvbench.errors import InputError
from mvbench.interop.matching import match_cameras, natural_key
from mvbench.interop.openpose import clean
from mvbench.keypoints import KeypointSet
from mvbench.layouts import Layout

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_CAM_REGEX = "-cam([A-Z])$"


def read_dlc_table(path: str | Path) -> tuple[pd.DataFrame, str]:
    """The DeepLabCut table of ``path`` (``.csv``/``.h5``) as a pandas DataFrame with columns
    (bodyparts, coords), and the scorer."""
    import pandas as pd

    path = Path(path)
    try:
        if path.suffix.lower() == ".csv":
            df = pd.read_csv(path, header=[0, 1, 2], index_col=0)
            if len(df) and str(df.index[0]).strip().lower() == "coords":  # multi-animal: a fourth header row
                df = pd.read_csv(path, header=[0, 1, 2, 3], index_col=0)
        elif path.suffix.lower() in (".h5", ".hdf5"):
            try:
                import tables  # noqa: F401
            except ModuleNotFoundError:
                raise InputError(path, "reading DeepLabCut .h5 needs PyTables: pip install tables "
                                       "(or pip install 'mvbench[interop]'), or export the .csv instead") from None
            df = pd.read_hdf(path)
        else:
            raise InputError(path, "a DeepLabCut output is .csv or .h5")
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise InputError(path, f"unreadable DeepLabCut file ({type(exc).__name__}: {exc})") from None
    cols = df.columns
    if cols.nlevels not in (3, 4) or "likelihood" not in set(cols.get_level_values(-1)):
        raise InputError(path, "not a DeepLabCut table (expected header rows scorer / bodyparts / coords "
                               "with x, y, likelihood)")
    scorer = str(cols.get_level_values(0)[0])
    df = df.droplevel(0, axis=1)
    if cols.nlevels == 4:  # multi-animal: keep the best-scoring individual
        like = df.xs("likelihood", axis=1, level=-1)
        best = like.T.groupby(level=0).mean().mean(axis=1).idxmax()
        df = df[best]
    return df, scorer


def bodyparts_of(df: pd.DataFrame) -> list[str]:
    """Body-part names of a DeepLabCut table, in column order."""
    seen = []
    for bp in df.columns.get_level_values(0):
        if bp not in seen:
            seen.append(str(bp))
    return seen


def read_dlc(path: str | Path, layout: Layout) -> KeypointSet:
    """One camera's DeepLabCut output as a :class:`KeypointSet` in ``layout`` (bodyparts by name;
    bodyparts the file lacks are missing). NaN or non-positive likelihood → missing."""
    df, _ = read_dlc_table(path)
    bps = bodyparts_of(df)
    T = len(df)
    out = np.full((T, len(layout), 3), np.nan)
    out[..., 2] = 0.0
    for bp in bps:
        if bp not in layout.index:
            raise InputError(path, f"bodypart {bp!r} is not in layout {layout.name}")
        j = layout.index[bp]
        out[:, j, 0] = df[(bp, "x")].to_numpy(dtype=np.float64)
        out[:, j, 1] = df[(bp, "y")].to_numpy(dtype=np.float64)
        out[:, j, 2] = df[(bp, "likelihood")].to_numpy(dtype=np.float64)
    out, _ = clean(out)  # the missing-value rule of the OpenPose reader
    try:
        frames = np.asarray(df.index, dtype=np.int64)
    except (TypeError, ValueError):
        frames = np.arange(T, dtype=np.int64)  # DLC writes image paths as the index for frame folders
    return KeypointSet(out.astype(np.float32), frames, layout.name)


def layout_from_bodyparts(name: str, bodyparts: list[str]) -> Layout:
    """A layout of DLC bodyparts: all of them body and non-facial; left/right pairs from the names."""
    return Layout(name, tuple(bodyparts), groups={"body": tuple(bodyparts), "nonfacial": tuple(bodyparts),
                                                   "face": (), "hands": ()})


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
        level = sorted((d for p in level for d in p.iterdir() if d.is_dir()), key=lambda p: natural_key(p.name))
    return [p for p in level if (p / "pose-2d").is_dir()]


def read_project(project: str | Path) -> tuple[dict, list[AniposeTrial]]:
    """Every trial of an anipose project (see the module docstring).

    Raises:
        InputError: no config.toml, no session with pose-2d/, a bad cam_regex or calibration.
    """
    from mvbench.camera import Rig

    project = Path(project).resolve()
    cfg_path = project / "config.toml"
    if not cfg_path.is_file():
        raise InputError(project, "no config.toml (not an anipose project)")
    try:
        cfg = load_toml(cfg_path)
    except Exception as exc:  # noqa: BLE001
        raise InputError(cfg_path, f"invalid TOML ({exc})") from None
    regex = cfg.get("triangulation", {}).get("cam_regex", cfg.get("cam_regex", DEFAULT_CAM_REGEX))
    try:
        cam_re = re.compile(regex)
    except re.error as exc:
        raise InputError(cfg_path, f"cam_regex {regex!r} is not a regular expression ({exc})") from None
    sessions = _sessions(project, int(cfg.get("nesting", 1)))
    if not sessions:
        raise InputError(project, f"no session folder with pose-2d/ at nesting {cfg.get('nesting', 1)}")
    trials = []
    for sess in sessions:
        calib = sess / "calibration" / "calibration.toml"
        if not calib.is_file():
            calib = project / "calibration" / "calibration.toml"
        if not calib.is_file():
            raise InputError(sess / "calibration", "no calibration.toml in the session or the project")
        names = Rig.load(calib).names
        groups: dict[str, dict[str, Path]] = {}
        files = sorted(p for p in (sess / "pose-2d").iterdir() if p.suffix.lower() in (".h5", ".csv"))
        # a .csv beside the .h5 of the same name is DLC's copy of it
        stems = {p.stem for p in files if p.suffix.lower() == ".csv"}
        files = [p for p in files if p.suffix.lower() == ".csv" or p.stem not in stems]
        for p in files:
            m = cam_re.search(p.stem)
            if m is None or not m.groups():
                raise InputError(p, f"cam_regex {regex!r} of {cfg_path.name} does not find a camera in the name")
            trial = (p.stem[:m.start()] + p.stem[m.end():]).strip("-_ ") or "trial"
            groups.setdefault(trial, {})[m.group(1)] = p
        for trial in sorted(groups, key=natural_key):
            mapping, rule = match_cameras(list(groups[trial]), names, where=sess / "pose-2d")
            by_cam = {mapping[c]: p for c, p in groups[trial].items()}
            trials.append(AniposeTrial(sess, trial, calib, {c: by_cam[c] for c in names if c in by_cam}, rule))
    return cfg, trials
