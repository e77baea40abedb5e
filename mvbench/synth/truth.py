"""Reading a synthetic recording's ``ground_truth.npz``.

The file holds the body's pose parameters (``root_R``, ``root_t``, ``joint_rotvec``,
``log_scale``, ``expression``; ``joint_rotvec`` deflated), ``frame_index``, ``cameras`` and the
per-camera ``visibility`` and ``sapiens_outlier`` masks (deflated). Its world keypoints are not stored (they were 3 MB of a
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


def load_ground_truth(path: str | Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The arrays of a ``ground_truth.npz`` (all, or only ``keys``), with ``keypoints_3d``
    ``[T, 308, 3]`` float64 world keypoints (mm) recomputed from the pose parameters when the file
    does not hold them (only when asked for: ``keys`` None or naming it).

    Raises:
        InputError: the file is missing or unreadable, or lacks the pose parameters or a key asked for.
    """
    from mvbench.skeleton import BodyPose

    p = Path(path)
    if not p.is_file():
        raise InputError(p, "ground truth not found (only synthetic cohorts have one)")
    try:
        with np.load(p, allow_pickle=False) as z:
            stored = {k: np.asarray(z[k]) for k in z.files if keys is None or k in keys or k in POSE_KEYS}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(p, f"unreadable ground truth ({type(exc).__name__}: {exc})") from None
    want = list(keys) if keys is not None else [*stored, *(["keypoints_3d"] if "keypoints_3d" not in stored else [])]
    if "keypoints_3d" in want and "keypoints_3d" not in stored:
        missing = [k for k in POSE_KEYS if k not in stored]
        if missing:
            raise InputError(p, f"no keypoints_3d and no pose parameter(s) {', '.join(missing)} to compute them from")
        stored["keypoints_3d"] = BodyPose(**{k: stored[k] for k in POSE_KEYS}).keypoints()
    lacking = [k for k in want if k not in stored]
    if lacking:
        raise InputError(p, f"ground truth lacks {', '.join(lacking)}")
    return {k: stored[k] for k in want}
