"""The whole-file checks of a recording's keypoint files, as ``mvbench validate`` makes them.

``evaluate`` reads only the sampled frames of each file; a file that ``validate`` refuses for a row
it does not read (a confidence of 7 at frame 3), or warns about (a detection at x = 1e30, no frames
at all), must still be refused or listed here, per file, so the two commands never disagree
(:func:`mvbench.validation.check_keypoint_file` judges for both).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mvbench.validation import check_keypoint_file

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Recording

UNUSABLE = "unusable"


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


def file_problems(recording: Recording, source: str, sizes: dict) -> tuple[list[tuple[str, ...]], set[str]]:
    """``(problems, refused)`` for ``source``'s files of ``recording``: ``(camera, text, "unusable")``
    for a file validate refuses (its camera in ``refused``), ``(camera, text)`` for each warning."""
    problems, refused = [], set()
    for cam in recording.session.cameras:
        path = recording.keypoint_path(source, cam)
        if not path.exists():
            continue
        check = check_keypoint_file(path, sizes.get(cam))
        if check.error is not None:
            problems.append((cam, check.error, UNUSABLE))
            refused.add(cam)
        problems.extend((cam, w) for w in check.warnings)
    return problems, refused
