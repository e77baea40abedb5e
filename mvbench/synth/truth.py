"""Reading a synthetic recording's ``ground_truth.npz``.

The file holds the body's pose parameters (``root_R``, ``root_t``, ``joint_rotvec``,
``log_scale``, ``expression``; ``joint_rotvec`` deflated), ``frame_index``, ``cameras`` and the
per-camera ``visibility`` and ``sapiens_outlier`` masks (deflated). Its world keypoints are not stored (they were 3 MB of a
3.5 MB file): :func:`load_ground_truth` recomputes them from the pose parameters with the same
code that wrote the cohort, bit-for-bit the arrays the detections were drawn from (~50 ms per
400 frames). A file that does hold ``keypoints_3d`` is read as it is.

A recording with a caregiver also holds the caregiver's pose parameters under the same names
prefixed ``caregiver_`` (``caregiver_root_R`` …), from which ``caregiver_keypoints_3d`` is
recomputed the same way, and (``C`` cameras, ``T`` frames, ``P = 2`` person slots):

(``identity_sapiens`` and ``identity_sam3d-sim``, one per keypoint source)

| key | dtype, shape | meaning |
| --- | --- | --- |
| ``identity_<source>`` | int8 (C, T, P) | whose each slot is: 0 infant, 1 caregiver, −1 empty |
| ``caregiver_in_view`` | bool (C, T) | the caregiver is in the camera's image (and detected there) |
| ``occluded_by_caregiver`` | bool (C, T, 308) | the infant's keypoints hidden behind the caregiver's body |

There ``visibility`` is the infant's self-occlusion and the caregiver's together (what its
detections were drawn from). See ``docs/synthetic.md``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from mvbench.errors import InputError

POSE_KEYS = ("root_R", "root_t", "joint_rotvec", "log_scale", "expression")
CAREGIVER_PREFIX = "caregiver_"
CAREGIVER_POSE_KEYS = tuple(CAREGIVER_PREFIX + k for k in POSE_KEYS)


def load_ground_truth(path: str | Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The arrays of a ``ground_truth.npz`` (all, or only ``keys``), with ``keypoints_3d``
    ``[T, 308, 3]`` float64 world keypoints (mm) recomputed from the pose parameters when the file
    does not hold them (only when asked for: ``keys`` None or naming it), and likewise
    ``caregiver_keypoints_3d`` from the ``caregiver_`` pose parameters of a recording with a caregiver.

    Raises:
        InputError: the file is missing or unreadable, or lacks the pose parameters or a key asked for.
    """
    from mvbench.skeleton import BodyPose

    p = Path(path)
    if not p.is_file():
        raise InputError(p, "ground truth not found (only synthetic cohorts have one)")
    try:
        with np.load(p, allow_pickle=False) as z:
            stored = {
                k: np.asarray(z[k])
                for k in z.files
                if keys is None
                or k in keys
                or k in POSE_KEYS
                or (k in CAREGIVER_POSE_KEYS and CAREGIVER_PREFIX + "keypoints_3d" in keys)
            }
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(p, f"unreadable ground truth ({type(exc).__name__}: {exc})") from None
    if keys is not None:
        want = list(keys)
    else:
        derived = ["keypoints_3d"] + (["caregiver_keypoints_3d"] if CAREGIVER_POSE_KEYS[0] in stored else [])
        want = [*stored, *(k for k in derived if k not in stored)]
    for prefix in ("", CAREGIVER_PREFIX):
        name = prefix + "keypoints_3d"
        if name not in want or name in stored:
            continue
        if prefix and not any(k in stored for k in CAREGIVER_POSE_KEYS):
            raise InputError(p, "ground truth lacks caregiver_keypoints_3d (no caregiver in this recording)")
        missing = [prefix + k for k in POSE_KEYS if prefix + k not in stored]
        if missing:
            raise InputError(
                p, f"no {name} and no pose parameter(s) {', '.join(missing)} to compute them from"
            )
        stored[name] = BodyPose(**{k: stored[prefix + k] for k in POSE_KEYS}).keypoints()
    lacking = [k for k in want if k not in stored]
    if lacking:
        raise InputError(p, f"ground truth lacks {', '.join(lacking)}")
    return {k: stored[k] for k in want}
