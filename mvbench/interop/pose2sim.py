"""Pose2Sim projects as labs lay them out → what a cohort needs.

A Pose2Sim project is a *session* folder holding the calibration and the trials, directly (a batch:
``Session/Trial_1``) or one level down per participant (``Session/P01/Trial_1``); a single trial may
also be a project of its own (calibration inside it). Found the way Pose2Sim finds them:

* **settings**: every ``Config.toml`` from the session folder down to the trial (and ``User/Config.toml``
  of the 0.4 layout), merged in that order, the trial's settings overriding its participant's and
  the session's (:func:`read_config`);
* **calibration**: the folder whose name contains "calib" in the session folder (the nearest
  ancestor of the trial that has one; ``[project] calib_folder_name`` when set). In it a Pose2Sim /
  anipose TOML is used when there is one; otherwise the Qualisys, Vicon, OptiTrack, EasyMocap,
  caliscope or FreeMoCap file found there is converted (:mod:`mvbench.calibfiles`);
* **2D**: per-camera JSON folders in ``pose-associated/`` when it exists (one person per frame
  after Pose2Sim's association), else ``pose/``; **videos**: the trial's ``videos/``, one per camera.
  Camera folders and videos are matched to calibration cameras by
  :func:`~mvbench.interop.matching.match_cameras`.

:func:`find_trials` lists the trials under a session or batch folder (``exclude_from_batch`` honoured).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from mvbench._toml import read_toml
from mvbench.errors import InputError
from mvbench.interop.matching import match_cameras, natural_key

# Config.toml's pose_model → layout; the RTMLib names of Pose2Sim ≥ 0.10 too (Body_with_feet is HALPE_26,
# Whole_body(_wrist) COCO_133, Body COCO_17; Lower_body runs HALPE_26)
POSE_MODELS = {
    "BODY_25B": "body25b",
    "BODY_25": "body25",
    "HALPE_26": "halpe26",
    "COCO_133": "coco_wholebody133",
    "COCO_17": "coco17",
    "COCO_133_WRIST": "coco_wholebody133",
    "BODY_WITH_FEET": "halpe26",
    "WHOLE_BODY": "coco_wholebody133",
    "WHOLE_BODY_WRIST": "coco_wholebody133",
    "BODY": "coco17",
    "LOWER_BODY": "halpe26",
}
LEVELS_UP = 3  # a trial's session folder is at most this many levels above it (session/participant/trial)
VIDEO_SUFFIXES = {".mp4", ".mov", ".m4v", ".avi", ".mkv"}
COHORT_VIDEO_SUFFIXES = {".mp4", ".mov", ".m4v"}  # containers a cohort's <camera>.mp4 may hold as they are


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _configs_in(folder: Path) -> list[Path]:
    return [p for p in (folder / "Config.toml", folder / "User" / "Config.toml") if p.is_file()]


def _calib_folders(folder: Path) -> list[Path]:
    try:
        return sorted(
            (p for p in folder.iterdir() if p.is_dir() and "calib" in p.name.lower()),
            key=lambda p: natural_key(p.name),
        )
    except OSError:
        return []


def session_root(trial: Path) -> Path | None:
    """The trial's session folder: the nearest of the trial and its ancestors (up to
    :data:`LEVELS_UP`) holding a folder whose name contains "calib"; None when none does."""
    for folder in [trial, *trial.parents][: LEVELS_UP + 1]:
        if _calib_folders(folder):
            return folder
    return None


def read_config(trial: Path, root: Path | None = None) -> tuple[dict, list[Path]]:
    """The trial's Pose2Sim settings: the ``Config.toml`` files from ``root`` (default: the session
    folder, else the highest ancestor within :data:`LEVELS_UP` that has one) down to the trial,
    merged in that order; returns ``(settings, files read)``."""
    chain = [trial, *trial.parents][: LEVELS_UP + 1]
    if root is None:
        root = session_root(trial)
    if root is not None and root in chain:
        chain = chain[: chain.index(root) + 1]
    else:
        with_cfg = [i for i, f in enumerate(chain) if _configs_in(f)]
        chain = chain[: with_cfg[-1] + 1] if with_cfg else [trial]
    found = [p for folder in reversed(chain) for p in _configs_in(folder)]
    cfg: dict = {}
    for p in found:
        cfg = _merge(cfg, read_toml(p, "Pose2Sim config"))
    return cfg, found


@dataclasses.dataclass
class Pose2SimTrial:
    """What :func:`read_trial` found: where, and how the camera folders map to calibration cameras."""

    trial: Path
    project: Path  # the session folder (the folder holding the calibration folder)
    config_files: list[Path]
    calibration: Path
    layout: str
    fps: float
    pose_dir: Path
    folders: dict[str, Path]  # calibration camera name -> JSON folder
    rule: str  # how the folders were matched: name | number | order
    videos: dict[str, Path] = dataclasses.field(default_factory=dict)  # calibration camera name -> video
    notes: list[str] = dataclasses.field(default_factory=list)

    @property
    def participant(self) -> str | None:
        """The participant folder between the session and the trial, when there is one."""
        if self.trial == self.project or self.trial.parent == self.project:
            return None
        return self.trial.parent.name


def _calibration_in(folder: Path, notes: list[str]) -> Path:
    """The calibration file of a calibration folder: the TOML one when there is one (Pose2Sim's own
    choice), else the one file or pair of another tool's format."""
    from mvbench.calibfiles import identify

    candidates = []
    for p in sorted(folder.iterdir(), key=lambda p: natural_key(p.name)):
        if p.is_file() and p.suffix.lower() not in {
            ".png",
            ".jpg",
            ".jpeg",
            ".mp4",
            ".avi",
            ".mov",
            ".json",
            ".py",
        }:
            fmt, _ = identify(p)
            if fmt is not None:
                candidates.append((fmt, p))
    if not candidates and identify(folder)[0] is not None:
        return folder  # intri.yml + extri.yml, or camera_array.toml, in the folder itself
    toml = [(f, p) for f, p in candidates if p.suffix.lower() == ".toml"]
    pick = toml or candidates
    if len(pick) > 1:
        calib = [(f, p) for f, p in pick if p.name.lower().startswith("calib")]
        pick = calib if len(calib) == 1 else pick
    if len(pick) > 1:
        if {f for f, _ in pick} == {"opencv"}:
            return folder
        raise InputError(
            folder,
            f"several calibration files ({', '.join(p.name for _, p in pick)}); "
            "choose one with --calibration",
        )
    if not pick:
        raise InputError(
            folder,
            "no calibration file (a Pose2Sim/anipose TOML, Qualisys .qca.txt, Vicon .xcp, "
            "OptiTrack .mcal, EasyMocap intri.yml + extri.yml, caliscope or FreeMoCap TOML); "
            "pass --calibration",
        )
    chosen = pick[0][1]
    others = [p.name for _, p in candidates if p != chosen]
    if others:
        notes.append(
            f"calibration {chosen.name} used (as Pose2Sim does); also in {folder.name}/: {', '.join(others)} "
            f"— see how they differ with: mvbench calibration compare {chosen} {folder / others[0]}"
        )
    return chosen


def _find_calibration(trial: Path, cfg: dict, explicit: Path | None, notes: list[str]) -> tuple[Path, Path]:
    """``(calibration file, session folder)``."""
    root = session_root(trial)
    if explicit is not None:
        return explicit, root or trial
    name = cfg.get("project", {}).get("calib_folder_name")
    for folder in [trial, *trial.parents][: LEVELS_UP + 1]:
        named = folder / name if name else None
        if named is not None and named.is_dir():
            return _calibration_in(named, notes), folder
        found = _calib_folders(folder)
        if len(found) > 1:
            raise InputError(
                folder,
                f"several calibration folders ({', '.join(p.name for p in found)}); pass --calibration",
            )
        if found:
            return _calibration_in(found[0], notes), folder
    raise InputError(
        trial,
        f"no folder whose name contains 'calib' in the trial or the {LEVELS_UP} folders above "
        "it (Pose2Sim's session layout); pass --calibration",
    )


def _fps(trial: Path, cfg: dict, explicit: float | None) -> float:
    if explicit:
        return float(explicit)
    rate = cfg.get("project", {}).get("frame_rate", "auto")
    if isinstance(rate, (int, float)) and rate > 0:
        return float(rate)
    from mvbench.video import probe

    for video in sorted((trial / "videos").glob("*")) if (trial / "videos").is_dir() else []:
        info = probe(video)
        if info is not None and info.fps > 0:
            return info.fps
    raise InputError(trial, f"frame_rate is {rate!r} in Config.toml and no video gives one; pass --fps")


def _videos(trial: Path, cfg: dict, names: list[str], notes: list[str]) -> dict[str, Path]:
    """The trial's videos per calibration camera (none when it has no ``videos/`` folder)."""
    folder = trial / cfg.get("project", {}).get("videos_folder_name", "videos")
    files = (
        sorted(
            (p for p in folder.glob("*") if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES),
            key=lambda p: natural_key(p.name),
        )
        if folder.is_dir()
        else []
    )
    if not files:
        return {}
    try:
        mapping, rule = match_cameras([p.stem for p in files], names, where=folder)
    except InputError as exc:
        notes.append(f"videos not imported: {exc.problem}")
        return {}
    out = {}
    for p in files:
        if p.suffix.lower() not in COHORT_VIDEO_SUFFIXES:
            notes.append(
                f"{p.name} not imported: a cohort holds MP4 videos (convert it, e.g. ffmpeg -i {p.name} "
                f"{p.stem}.mp4)"
            )
            continue
        out[mapping[p.stem]] = p
    return {c: out[c] for c in names if c in out}


def _pose_dir(trial: Path, cfg: dict) -> Path | None:
    proj = cfg.get("project", {})
    for name in (
        proj.get("poseAssociated_folder_name", "pose-associated"),
        proj.get("pose_folder_name", "pose"),
    ):
        d = trial / name
        if d.is_dir() and any(p.is_dir() and any(p.glob("*.json")) for p in d.iterdir()):
            return d
    return None


def find_trials(path: str | Path) -> list[Path]:
    """The trials of a Pose2Sim trial, participant, session or batch folder: ``path`` itself when it
    holds 2D (``pose-associated/`` or ``pose/`` with per-camera JSON folders), else every folder below
    it (up to :data:`LEVELS_UP` levels) that does, in natural order, less the ones the session's
    ``[project] exclude_from_batch`` names.

    Raises:
        InputError: no trial found.
    """
    root = Path(path).resolve()
    if not root.is_dir():
        raise InputError(root, "not a directory")
    if _pose_dir(root, read_config(root)[0]) is not None:
        return [root]
    found: list[Path] = []
    level = [root]
    for _ in range(LEVELS_UP):
        nxt = []
        for folder in level:
            for sub in sorted((p for p in folder.iterdir() if p.is_dir()), key=lambda p: natural_key(p.name)):
                if "calib" in sub.name.lower() or sub.name.startswith("."):
                    continue
                if _pose_dir(sub, read_config(sub)[0]) is not None:
                    found.append(sub)
                else:
                    nxt.append(sub)
        level = nxt
    excluded = set(read_config(root)[0].get("project", {}).get("exclude_from_batch", []) or [])
    trials = [t for t in found if t.name not in excluded]
    if not trials:
        raise InputError(
            root,
            "no Pose2Sim trial here (no pose-associated/ or pose/ folder with per-camera JSON "
            f"folders in it or the {LEVELS_UP} levels below){_no_2d_hint(root)}",
        )
    return trials


def _no_2d_hint(folder: Path) -> str:
    """What to run for 2D keypoints: Pose2Sim's pose estimation, or ``mvbench predict`` on the videos
    (when the folder or a trial below it has some)."""
    from mvbench.validation import PREDICT_HINT

    video = (
        next(
            (
                p
                for p in folder.rglob("*")
                if p.suffix.lower() in (".mp4", ".avi", ".mov", ".mkv")
                and "calib" not in str(p.relative_to(folder)).lower()
            ),
            None,
        )
        if folder.is_dir()
        else None
    )
    if video is None:
        return "; run Pose2Sim's pose estimation first"
    return (
        f"; it has videos ({video.relative_to(folder)}, ...) but no 2D keypoints: run Pose2Sim's pose "
        f"estimation, or put the videos and the calibration in a cohort (COHORT/<subject>/<session>/"
        f"<recording>/videos/<camera>.mp4, docs/formats.md) and {PREDICT_HINT}"
    )


def read_trial(
    trial: str | Path,
    calibration_names: list[str] | None = None,
    layout: str | None = None,
    calibration: str | Path | None = None,
    fps: float | None = None,
) -> Pose2SimTrial:
    """Locate everything of a Pose2Sim trial (see the module docstring).

    Args:
        trial: the trial (or single-trial project) folder.
        calibration_names: camera names of the calibration (read from it when None).
        layout, calibration, fps: override what the folders say.

    Raises:
        InputError: a part is missing or ambiguous (naming the folder and what to pass).
    """
    trial = Path(trial).resolve()
    if not trial.is_dir():
        raise InputError(trial, "not a directory")
    cfg, files = read_config(trial)
    notes: list[str] = []
    calib, project = _find_calibration(trial, cfg, Path(calibration) if calibration else None, notes)
    if layout is None:
        model = str(cfg.get("pose", {}).get("pose_model", "")).upper()
        if not model:
            where = ", ".join(str(p) for p in files) or "no Config.toml found"
            raise InputError(
                trial,
                f"no [pose] pose_model in the Config.toml files from the session down ({where}); "
                "pass --layout",
            )
        if model not in POSE_MODELS:
            raise InputError(
                files[-1] if files else trial,
                f"pose_model {model!r} has no shipped layout "
                f"(known: {', '.join(sorted(POSE_MODELS))}); pass --layout with a layout of yours",
            )
        layout = POSE_MODELS[model]
    pose_dir = _pose_dir(trial, cfg)
    if pose_dir is None:
        raise InputError(
            trial, f"no pose-associated/ or pose/ folder with per-camera JSON folders{_no_2d_hint(trial)}"
        )
    folders = sorted(
        (p for p in pose_dir.iterdir() if p.is_dir() and any(p.glob("*.json"))),
        key=lambda p: natural_key(p.name),
    )
    if calibration_names is None:
        from mvbench.calibfiles import read_rig

        calibration_names = read_rig(calib).names
    mapping, rule = match_cameras([p.name for p in folders], calibration_names, where=pose_dir)
    by_cam = {mapping[p.name]: p for p in folders}
    ordered = {c: by_cam[c] for c in calibration_names if c in by_cam}
    videos = _videos(trial, cfg, list(ordered), notes)
    return Pose2SimTrial(
        trial, project, files, calib, layout, _fps(trial, cfg, fps), pose_dir, ordered, rule, videos, notes
    )


def copy_videos(videos: dict[str, Path], recording: Path, overwrite: bool = False) -> list[Path]:
    """Copy each camera's video to ``recording/videos/<camera>.mp4`` (atomically); existing videos
    are kept unless ``overwrite``."""
    import shutil

    from mvbench._atomic import atomic_path

    written = []
    for cam, src in videos.items():
        dst = recording / "videos" / f"{cam}.mp4"
        if dst.exists() and not overwrite:
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
        written.append(dst)
    return written
