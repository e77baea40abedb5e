"""Checks of keypoints and calibration against the images (warnings of ``mvbench validate`` and of
``mvbench evaluate``, which list the same ones).

Two things a file-by-file check cannot see: a calibration whose image size differs from the
videos' (a 1088-pixel calibration for 1080-pixel videos shifts every principal point), and
detections outside the image (a wrong image size, a wrong layout or pixel units). Both are
reported as warnings: the files are readable and the commands run, but the numbers may be off.
"""

from __future__ import annotations

import functools
import os
from typing import TYPE_CHECKING

from mvbench.cohort import Problem
from mvbench.errors import InputError
from mvbench.video import probe
from mvbench.keypoint_checks import check_keypoint_file
from mvbench.validation import outside_image as outside_image

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Session


def video_size(path) -> tuple[int, int] | None:
    """``(width, height)`` of a video file, or None when it cannot be opened. Memoised per process
    while the file is unchanged (size, mtime, inode, ctime): evaluate asks once per recording of a
    session."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return _video_size(str(path), (st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns))


@functools.lru_cache(maxsize=1024)
def _video_size(path: str, stamp: tuple) -> tuple[int, int] | None:
    info = probe(path)
    return (info.width, info.height) if info is not None and info.width > 0 and info.height > 0 else None


def camera_sizes(session: Session, rig: Rig) -> tuple[list[Problem], dict[str, tuple[int, int] | None]]:
    """``(warnings, sizes)``: a :class:`~mvbench.cohort.Problem` per camera whose calibration size
    differs from its video's, and each camera's image size (its first video's, else the
    calibration's; None when neither says)."""
    warnings, sizes = [], {}
    for cam in session.cameras:
        cal = tuple(rig[cam].size)
        seen = None
        for rec in session.recordings:
            vid = rec.video_path(cam)
            if vid.exists():
                seen = video_size(vid)
                if seen is not None and cal != (0, 0) and seen != cal:
                    warnings.append(
                        Problem(
                            str(vid),
                            f"video is {seen[0]}×{seen[1]} but the calibration of camera "
                            f"{cam} says {cal[0]}×{cal[1]} ({session.calibration_path})",
                        )
                    )
                break
        sizes[cam] = seen or (cal if cal != (0, 0) else None)
    return warnings, sizes


def image_warnings(cohort, sources: list[str] | None = None) -> list[Problem]:
    """One :class:`~mvbench.cohort.Problem` per camera whose calibration size differs from its
    video's, and per warning of a keypoint file (:func:`mvbench.keypoint_checks.check_keypoint_file`:
    detections outside the image, no frames)."""
    warnings: list[Problem] = []
    for session in cohort.sessions:
        try:
            rig = session.rig()
        except InputError:
            continue  # reported by validate_cohort
        found, sizes = camera_sizes(session, rig)
        warnings += found
        for rec in session.recordings:
            for source in sources or rec.sources():
                for cam in session.cameras:
                    p = rec.keypoint_path(source, cam)
                    if not p.exists():
                        continue
                    for w in check_keypoint_file(p, sizes.get(cam)).warnings:  # errors: validate_cohort's
                        path, _, text = w.partition(": ")
                        warnings.append(Problem(path, text))
    return warnings
