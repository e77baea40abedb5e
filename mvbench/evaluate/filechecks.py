"""The whole-file checks of a recording's keypoint files, as ``mvbench validate`` makes them.

``evaluate`` reads only the sampled frames of each file; a file that ``validate`` refuses for a row
it does not read (a confidence of 7 at frame 3), or warns about (a detection at x = 1e30, no frames
at all), must still be refused or listed here, per file, so the two commands never disagree
(:func:`mvbench.keypoint_checks.check_keypoint_file` judges for both).

The verdicts are kept in the evaluate cache, ``CACHE/checks/<subject>__<session>__<recording>__<source>.json``,
keyed per camera on the file's path, content digest and image size: a rerun, or a new model beside
cached ones, does not read any file again to judge it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from mvbench import _atomic, _digest
from mvbench._digest import file_digest
from mvbench.keypoint_checks import FileCheck, check_keypoint_file

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Recording

UNUSABLE = "unusable"
CHECKS_VERSION = 1  # bumped when check_keypoint_file's verdicts change


def image_sizes(recording: Recording, rig: Rig) -> tuple[list[tuple[str, ...]], dict]:
    """``(problems, sizes)``: each camera's image size (:func:`mvbench.image_checks.camera_sizes`), and
    its video-size warnings as ``(camera, text)`` on the session's first recording only (one per
    camera, as validate lists them)."""
    from mvbench.image_checks import camera_sizes

    found, sizes = camera_sizes(recording.session, rig)
    first = recording.session.recordings[:1] == [recording]
    cams = {str(recording.video_path(c)): c for c in recording.session.cameras}
    problems = [(cams.get(p.path, ""), str(p)) for p in found] if first else []
    return problems, sizes


def file_problems(
    recording: Recording, source: str, sizes: dict, cache_dir: str | Path | None = None
) -> tuple[list[tuple[str, ...]], set[str]]:
    """``(problems, refused)`` for ``source``'s files of ``recording``: ``(camera, text, "unusable")``
    for a file validate refuses (its camera in ``refused``), ``(camera, text)`` for each warning;
    the verdicts kept in ``cache_dir`` (module docstring)."""
    s = recording.session
    memo_path = (
        None
        if cache_dir is None
        else (Path(cache_dir) / "checks" / f"{s.subject}__{s.name}__{recording.name}__{source}.json")
    )
    memo = _read(memo_path)
    kept, changed = {}, False
    problems, refused = [], set()
    for cam in s.cameras:
        path = recording.keypoint_path(source, cam)
        if not path.exists():
            continue
        stamp = _digest.key(f"v{CHECKS_VERSION}|{path}|{file_digest(path)}|{sizes.get(cam)}")
        entry = memo.get(cam)
        if entry is not None and entry.get("key") == stamp:
            check = FileCheck(entry.get("error"), tuple(entry.get("warnings", ())))
        else:
            check, changed = check_keypoint_file(path, sizes.get(cam)), True
        kept[cam] = dict(key=stamp, error=check.error, warnings=list(check.warnings))
        if check.error is not None:
            problems.append((cam, check.error, UNUSABLE))
            refused.add(cam)
        problems.extend((cam, w) for w in check.warnings)
    if memo_path is not None and (changed or kept.keys() != memo.keys()):
        _atomic.write_text(memo_path, json.dumps(kept, sort_keys=True))
    return problems, refused


def _read(path: Path | None) -> dict:
    if path is None:
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
