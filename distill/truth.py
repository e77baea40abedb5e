"""Ground truth of a synthetic recording, expressed as body parameters in one camera's frame.

Reads ``<recording>/ground_truth.npz`` (written by ``mvbench synth``) and the session's true
calibration (``calibration_true.toml``, else ``calibration.toml``). The synthetic teacher and the
synthetic feature source both start from here; real cohorts have no such file.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Bool, Float, Int

from mvbench.errors import InputError

if TYPE_CHECKING:
    from distill.body import BodyRig
    from mvbench.camera import Camera
    from mvbench.cohort import Recording, Session

TRUE_CALIBRATION = "calibration_true.toml"


@functools.lru_cache(maxsize=32)
def _load_gt(path: str) -> dict:
    from mvbench.synth import load_ground_truth
    from mvbench.synth.truth import POSE_KEYS

    return load_ground_truth(path, keys=("frame_index", *POSE_KEYS))


@functools.lru_cache(maxsize=32)
def _true_rig(session_path: str, calibration: str):
    from mvbench import read_rig

    p = Path(session_path) / TRUE_CALIBRATION
    return read_rig(p if p.is_file() else Path(session_path) / calibration)


def true_camera(recording: Recording, camera: str) -> Camera:
    """The session's true :class:`mvbench.Camera` named ``camera``."""
    rig = _true_rig(str(recording.session.path), recording.session.calibration)
    if camera not in rig.names:
        raise InputError(recording.session.path / TRUE_CALIBRATION, f"no camera {camera!r}")
    return rig[camera]


def true_pose_camera(
    recording: Recording, camera: str, frame_index: Int[np.ndarray, " T"]
) -> dict[str, np.ndarray]:
    """True pose of the requested frames in ``camera``'s frame.

    Returns:
        dict with ``valid [T] bool`` (frame exists in the ground truth), ``root_R [T,3,3]`` body →
        camera, ``root_t [T,3]`` mm, ``joint_rotvec [T,J,3]``, ``log_scale [11]``, ``expression [T,6]``
        (rows of invalid frames hold frame 0's values, never NaN, so encoders stay finite).
    """
    gt = _load_gt(str(recording.ground_truth_path))
    cam = true_camera(recording, camera)
    fi = np.asarray(frame_index, np.int64)
    pos = np.searchsorted(gt["frame_index"], fi)
    pos_c = np.clip(pos, 0, len(gt["frame_index"]) - 1)
    valid = (pos < len(gt["frame_index"])) & (gt["frame_index"][pos_c] == fi)
    pos_c = np.where(valid, pos_c, 0)
    R, t = np.asarray(cam.R, np.float64), np.asarray(cam.t, np.float64)
    return dict(
        valid=valid,
        root_R=np.einsum("ij,tjk->tik", R, gt["root_R"][pos_c]),
        root_t=gt["root_t"][pos_c] @ R.T + t,
        joint_rotvec=gt["joint_rotvec"][pos_c],
        log_scale=gt["log_scale"],
        expression=gt["expression"][pos_c],
    )


def true_params(
    rig: BodyRig, recording: Recording, camera: str, frame_index: Int[np.ndarray, " T"]
) -> tuple[Float[np.ndarray, "T P"], Bool[np.ndarray, " T"]]:
    """``([T, P] float64 parameter vectors in the camera frame, [T] valid)`` under ``rig``'s layout."""
    from distill.params import encode

    p = true_pose_camera(recording, camera, frame_index)
    z = encode(rig, p["root_R"], p["root_t"], p["joint_rotvec"], p["log_scale"], p["expression"])
    return z, p["valid"]


def session_role(session: Session) -> str:
    """The session's ``role`` from session.toml (``train`` when absent); parsed by the cohort loader."""
    return session.role or "train"
