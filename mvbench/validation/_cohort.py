"""Checks of ``session.toml`` files and of a cohort's folder tree."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mvbench.errors import InputError
from mvbench.validation._keypoints import check_name

if TYPE_CHECKING:
    from mvbench.cohort import Cohort, Session


def check_session_fields(data: dict, toml_path: Path) -> None:
    """``session.toml``: cameras a non-empty list of unique plain names; subject and session plain
    names; fps a positive number; calibration a file inside the session folder."""
    cams = data.get("cameras")
    if not isinstance(cams, list) or not cams or not all(isinstance(c, str) for c in cams):
        raise InputError(
            toml_path, '\'cameras\' must be a non-empty list of camera names, e.g. ["cam01", "cam02"]'
        )
    for c in cams:
        check_name("camera", c, toml_path)
    dup = sorted({c for c in cams if cams.count(c) > 1})
    if dup:
        raise InputError(toml_path, f"'cameras' lists {', '.join(dup)} more than once")
    for key in ("subject", "session"):
        if key in data:
            check_name(key, data[key] if isinstance(data[key], str) else str(data[key]), toml_path)
    if "fps" in data:
        fps = data["fps"]
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
            raise InputError(toml_path, f"'fps' must be a positive number, got {fps!r}")
    calib = data.get("calibration", "calibration.toml")
    if not isinstance(calib, str) or not calib:
        raise InputError(toml_path, f"'calibration' must be a file name, got {calib!r}")
    target = (toml_path.parent / calib).resolve()
    if toml_path.parent.resolve() not in target.parents:
        raise InputError(
            toml_path,
            f"'calibration' = {calib!r} points outside the session folder; "
            f"put the calibration file in {toml_path.parent}",
        )


def looks_like_session(folder: Path) -> bool:
    """A folder holding a calibration file or a recording (``<rec>/keypoints`` or ``<rec>/videos``)."""
    if (folder / "calibration.toml").is_file():
        return True
    try:
        return any(
            p.is_dir() and ((p / "keypoints").is_dir() or (p / "videos").is_dir()) for p in folder.iterdir()
        )
    except OSError:
        return False


def cohort_tree_problems(root: Path, sessions: Sequence[Session]) -> list[tuple[str, str]]:
    """Structural faults of a cohort tree, as ``(path, problem)``.

    - a ``<subject>/<session>`` folder that holds recordings or a calibration but no ``session.toml``
      (it would silently drop out of every table);
    - two ``session.toml`` that claim the same subject and session (they would be merged into one).
    """
    problems = []
    have = {s.path.resolve() for s in sessions}
    for folder in sorted(p for p in root.glob("*/*") if p.is_dir()):
        if any(part.startswith(".") for part in folder.relative_to(root).parts):
            continue
        if folder.resolve() not in have and looks_like_session(folder):
            problems.append(
                (
                    str(folder / "session.toml"),
                    "missing: this folder holds recordings but no session.toml, so it would be "
                    "left out; add session.toml (subject, session, cameras, calibration)",
                )
            )
    claims: dict = {}
    for s in sessions:
        claims.setdefault((s.subject, s.name), []).append(s.path)
    for (subject, session), paths in claims.items():
        for p in paths[1:]:
            problems.append(
                (
                    str(p / "session.toml"),
                    f"claims subject {subject!r} session {session!r}, as {paths[0] / 'session.toml'} "
                    f"does; give each session folder its own subject/session",
                )
            )
    return problems


def listed_but_missing(cohort: Cohort) -> list[tuple[Path, str, dict]]:
    """Recordings a ``session.toml`` lists (``recordings = [...]``) that have no folder with
    ``keypoints/`` or ``videos/``, and held-out subjects the cohort's ``cohort.toml`` lists
    (``heldout = [...]``) that have no recording: ``(path, problem, where)`` with ``where`` the
    subject, session and recording names (as a problems.csv row has them). Either would otherwise
    drop out of every table without a word."""
    out = []
    for s in cohort.sessions:
        have = {r.name for r in s.recordings}
        for name in s.listed or ():
            if name not in have:
                out.append(
                    (
                        s.path / name,
                        f"recording {name} is listed in {s.path / 'session.toml'} but missing "
                        f"(no folder with keypoints/ or videos/): restore it, or take it off the list",
                        dict(subject=s.subject, session=s.name, recording=name),
                    )
                )
    with_data = {subj.name for subj in cohort.subjects if subj.recordings}
    for name in cohort.heldout or ():
        if name not in with_data:
            out.append(
                (
                    cohort.path / name,
                    f"held-out subject {name} is listed in {cohort.path / 'cohort.toml'} but "
                    f"has no recording (no <subject>/<session>/session.toml with recordings)",
                    dict(subject=name, session="", recording=""),
                )
            )
    return out


def check_source_present(cohort: Cohort, source: str, option: str = "--reference") -> None:
    """``source`` must be a keypoint source of at least one recording (a typo otherwise gives
    tables with nothing in them)."""
    check_name("source", source, None)
    seen = set()
    for rec in cohort.recordings:
        srcs = rec.sources()
        if source in srcs:
            return
        seen.update(srcs)
    with_video = sum((rec.path / "videos").is_dir() for rec in cohort.recordings)
    hint = f"; {with_video} recording(s) have videos: {PREDICT_HINT}" if with_video and not seen else ""
    raise InputError(
        None,
        f"{option} {source!r} is a keypoint source of no recording in {cohort.path} "
        f"(sources there: {', '.join(sorted(seen)) or 'none'}){hint}",
    )


#: what to say where a recording has videos but no 2D keypoints
PREDICT_HINT = (
    "make 2D keypoints from them with `mvbench predict COHORT --model onnx:PATH|torch:PATH|"
    "module:pkg.mod:factory --boxes BOXES --out-source NAME` (ONNX or torch top-down models such "
    "as RTMPose, RTMW, ViTPose or Sapiens: docs/models.md)"
)
