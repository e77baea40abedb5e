"""Reading a synthetic recording's ``ground_truth.npz``.

The file holds the body's pose parameters (``root_R``, ``root_t``, ``joint_rotvec``,
``log_scale``, ``expression``), ``frame_index``, ``cameras`` and the per-camera ``visibility`` and
``sapiens_outlier`` masks (deflated). Its world keypoints are not stored (they were 3 MB of a
3.5 MB file): :func:`load_ground_truth` recomputes them from the pose parameters with the same
code that wrote the cohort, bit-for-bit the arrays the detections were drawn from (~50 ms per
400 frames). Files written before this change, which hold ``keypoints_3d``, are read as they are.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from mvbench.errors import InputError

POSE_KEYS = ("root_R", "root_t", "joint_rotvec", "log_scale", "expression")


def world_keypoints(root_R: np.ndarray, root_t: np.ndarray, joint_rotvec: np.ndarray, log_scale: np.ndarray,
                    expression: np.ndarray) -> np.ndarray:
    """``[T, 308, 3]`` float64 goliath308 world keypoints (mm) of a body pose."""
    from mvbench.skeleton import BodyPose, keypoints_world

    pose = BodyPose(root_R=root_R, root_t=root_t, joint_rotvec=joint_rotvec, log_scale=log_scale,
                    expression=expression)
    pos, rot = pose.joints()
    return keypoints_world(pos, rot, pose.log_scale, pose.expression)


def load_ground_truth(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of a ``ground_truth.npz``, with ``keypoints_3d`` ``[T, 308, 3]`` float64 world
    keypoints (mm) recomputed from the pose parameters when the file does not hold them.

    Raises:
        InputError: the file is missing or unreadable, or lacks the pose parameters.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "ground truth not found (only synthetic cohorts have one)")
    try:
        with np.load(p, allow_pickle=False) as z:
            gt = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(p, f"unreadable ground truth ({type(exc).__name__}: {exc})") from None
    if "keypoints_3d" not in gt:
        missing = [k for k in POSE_KEYS if k not in gt]
        if missing:
            raise InputError(p, f"no keypoints_3d and no pose parameter(s) {', '.join(missing)} to compute them from")
        gt["keypoints_3d"] = world_keypoints(*(gt[k] for k in POSE_KEYS))
    return gt
