"""A Pose2Sim trial or project folder → what a cohort needs.

Pose2Sim folders (any version since 0.4): ``Config.toml`` in the trial, its parent (a batch
project) or their ``User/`` folder, trial settings overriding the project's; the calibration in the
``calibration/`` folder of the trial or the project (``Calib*.toml``, metres); per-camera JSON folders
in ``pose-associated/`` when it exists (one person per frame after Pose2Sim's association), else
``pose/`` (every person kept, as :mod:`mvbench.interop.openpose` reads them). Camera folders are
matched to calibration cameras by :func:`~mvbench.interop.matching.match_cameras`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from mvbench.calibfiles._toml import load_toml
from mvbench.errors import InputError
from mvbench.interop.matching import match_cameras, natural_key

# Config.toml's pose_model → layout; the RTMLib names of Pose2Sim ≥ 0.10 too (Body_with_feet is HALPE_26,
# Whole_body(_wrist) COCO_133, Body COCO_17; Lower_body runs HALPE_26)
POSE_MODELS = {"BODY_25B": "body25b", "BODY_25": "body25", "HALPE_26": "halpe26", "COCO_133": "coco_wholebody133",
               "COCO_17": "coco17", "COCO_133_WRIST": "coco_wholebody133", "BODY_WITH_FEET": "halpe26",
               "WHOLE_BODY": "coco_wholebody133", "WHOLE_BODY_WRIST": "coco_wholebody133", "BODY": "coco17",
               "LOWER_BODY": "halpe26"}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_config(trial: Path) -> tuple[dict, list[Path]]:
    """The trial's Pose2Sim configuration (project's, then trial's, merged) and the files read."""
    found = []
    for folder in (trial.parent, trial):
        for p in (folder / "Config.toml", folder / "User" / "Config.toml"):
            if p.is_file() and p not in found:
                found.append(p)
    cfg: dict = {}
    for p in found:
        try:
            cfg = _merge(cfg, load_toml(p))
        except Exception as exc:  # noqa: BLE001
            raise InputError(p, f"invalid TOML ({exc})") from None
    return cfg, found


@dataclasses.dataclass
class Pose2SimTrial:
    """What :func:`read_trial` found: where, and how the camera folders map to calibration cameras."""

    trial: Path
    project: Path
    config_files: list[Path]
    calibration: Path
    layout: str
    fps: float
    pose_dir: Path
    folders: dict[str, Path]  # calibration camera name -> JSON folder
    rule: str  # how the folders were matched: name | number | order


def _find_calibration(trial: Path, cfg: dict, explicit: Path | None) -> Path:
    if explicit is not None:
        return explicit
    name = cfg.get("project", {}).get("calib_folder_name", "calibration")
    for folder in (trial / name, trial.parent / name):
        if folder.is_dir():
            tomls = sorted(folder.glob("*.toml"))
            if len(tomls) == 1:
                return tomls[0]
            calib = [p for p in tomls if p.name.lower().startswith("calib")]
            if len(calib) == 1:
                return calib[0]
            if tomls:
                raise InputError(folder, f"several calibration files ({', '.join(p.name for p in tomls)}); choose one with --calibration")
            raise InputError(folder, "no .toml calibration (a Qualisys/Vicon/OpenCap file needs Pose2Sim's "
                                     "calibration conversion first, or pass --calibration)")
    raise InputError(trial, f"no '{name}' folder in the trial or its parent; pass --calibration")


def _fps(trial: Path, cfg: dict, explicit: float | None) -> float:
    if explicit:
        return float(explicit)
    rate = cfg.get("project", {}).get("frame_rate", "auto")
    if isinstance(rate, (int, float)) and rate > 0:
        return float(rate)
    import cv2

    for video in sorted((trial / "videos").glob("*")) if (trial / "videos").is_dir() else []:
        cap = cv2.VideoCapture(str(video))
        fps = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
        cap.release()
        if fps and fps > 0:
            return float(fps)
    raise InputError(trial, f"frame_rate is {rate!r} in Config.toml and no video gives one; pass --fps")


def read_trial(trial: str | Path, calibration_names: list[str] | None = None, layout: str | None = None,
               calibration: str | Path | None = None, fps: float | None = None) -> Pose2SimTrial:
    """Locate everything of a Pose2Sim trial (see the module docstring).

    Args:
        trial: the trial (or single-trial project) folder.
        calibration_names: camera names of the calibration (read from it when None).
        layout, calibration, fps: override what the folder says.

    Raises:
        InputError: a part is missing or ambiguous (naming the folder and what to pass).
    """
    trial = Path(trial).resolve()
    if not trial.is_dir():
        raise InputError(trial, "not a directory")
    cfg, files = read_config(trial)
    calib = _find_calibration(trial, cfg, Path(calibration) if calibration else None)
    if layout is None:
        model = str(cfg.get("pose", {}).get("pose_model", "")).upper()
        if not model:
            raise InputError(trial, "no Config.toml with [pose] pose_model found; pass --layout")
        if model not in POSE_MODELS:
            raise InputError(files[-1] if files else trial, f"pose_model {model!r} has no shipped layout "
                             f"(known: {', '.join(sorted(POSE_MODELS))}); pass --layout with a layout of yours")
        layout = POSE_MODELS[model]
    proj = cfg.get("project", {})
    pose_dir = None
    for name in (proj.get("poseAssociated_folder_name", "pose-associated"), proj.get("pose_folder_name", "pose")):
        d = trial / name
        if d.is_dir() and any(p.is_dir() and any(p.glob("*.json")) for p in d.iterdir()):
            pose_dir = d
            break
    if pose_dir is None:
        raise InputError(trial, "no pose-associated/ or pose/ folder with per-camera JSON folders "
                                "(run Pose2Sim's pose estimation first)")
    folders = sorted((p for p in pose_dir.iterdir() if p.is_dir() and any(p.glob("*.json"))),
                     key=lambda p: natural_key(p.name))
    if calibration_names is None:
        from mvbench.camera import Rig

        calibration_names = Rig.load(calib).names
    mapping, rule = match_cameras([p.name for p in folders], calibration_names, where=pose_dir)
    by_cam = {mapping[p.name]: p for p in folders}
    ordered = {c: by_cam[c] for c in calibration_names if c in by_cam}
    project = calib.parent.parent
    return Pose2SimTrial(trial, project, files, calib, layout, _fps(trial, cfg, fps), pose_dir, ordered, rule)
