"""Checks of keypoints and calibration against the images (``mvbench validate`` warnings).

Two things a file-by-file check cannot see: a calibration whose image size differs from the
videos' (a 1088-pixel calibration for 1080-pixel videos shifts every principal point), and
detections outside the image (a wrong image size, a wrong layout or pixel units). Both are
reported as warnings: the files are readable and the commands run, but the numbers may be off.
"""

from __future__ import annotations

import numpy as np

from mvbench.cohort import Problem
from mvbench.errors import InputError


def video_size(path) -> tuple[int, int] | None:
    """``(width, height)`` of a video file, or None when it cannot be opened."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return None
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        return (w, h) if w > 0 and h > 0 else None
    finally:
        cap.release()


def outside_image(keypoints: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``[T, J]`` True where a detection (confidence > 0, finite) lies outside a ``(W, H)`` image
    (pixel centres 0 … W−1, so the image spans −0.5 … W−0.5)."""
    k = np.asarray(keypoints, dtype=np.float64)
    det = (np.nan_to_num(k[..., 2]) > 0) & np.isfinite(k[..., :2]).all(-1)
    x, y = k[..., 0], k[..., 1]
    with np.errstate(invalid="ignore"):
        out = (x < -0.5) | (x > size[0] - 0.5) | (y < -0.5) | (y > size[1] - 0.5)
    return det & out


def image_warnings(cohort, sources: list[str] | None = None) -> list[Problem]:
    """One :class:`~mvbench.cohort.Problem` per camera whose calibration size differs from its
    video's, and per keypoint file with detections outside the image."""
    warnings: list[Problem] = []
    for session in cohort.sessions:
        try:
            rig = session.rig()
        except InputError:
            continue  # reported by validate_cohort
        sizes = {}
        for cam in session.cameras:
            cal = tuple(rig[cam].size)
            seen = None
            for rec in session.recordings:
                vid = rec.video_path(cam)
                if vid.exists():
                    seen = video_size(vid)
                    if seen is not None and cal != (0, 0) and seen != cal:
                        warnings.append(Problem(str(vid), f"video is {seen[0]}×{seen[1]} but the calibration of camera "
                                                          f"{cam} says {cal[0]}×{cal[1]} ({session.calibration_path})"))
                    break
            sizes[cam] = seen or (cal if cal != (0, 0) else None)
        for rec in session.recordings:
            for source in sources or rec.sources():
                for cam in session.cameras:
                    p = rec.keypoint_path(source, cam)
                    if sizes.get(cam) is None or not p.exists():
                        continue
                    try:
                        kp = rec.load(source, cam)
                    except InputError:
                        continue  # reported by validate_cohort
                    out = outside_image(kp.keypoints, sizes[cam])
                    n = int(out.sum())
                    if n:
                        det = int(((np.nan_to_num(kp.keypoints[..., 2]) > 0)
                                   & np.isfinite(kp.keypoints[..., :2]).all(-1)).sum())
                        xs, ys = kp.keypoints[..., 0][out], kp.keypoints[..., 1][out]
                        W, H = sizes[cam]
                        warnings.append(Problem(str(p), f"{n} of {det} detections lie outside the {W}×{H} image "
                                                        f"(x {xs.min():.0f}…{xs.max():.0f}, y {ys.min():.0f}…{ys.max():.0f})"))
    return warnings
