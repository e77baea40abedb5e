"""Simulated monocular 3D models (``sam3d-sim``): what an adult-trained model makes of an infant.

A monocular model sees the true body but predicts it with adult proportions, at a wrong global
depth/scale, with per-joint biases that are stable for an infant and a little per-frame jitter;
its 2D keypoints are the projection of its own camera-frame 3D plus a small 2D offset. The errors
are controlled per infant (drawn once from the infant's own stream), so later stages can check
that PA-MPJPE and PCK respond to them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from mvbench.camera import Rig, project_camera_frame
from mvbench.skeleton import ADULT_LOG_SCALE, BodyPose
from mvbench.skeleton import keypoints_world as _keypoints_world
from mvbench.synth.detections import in_image

N_MODEL_KEYPOINTS = 70  # mhr70 = Goliath's first 70


@dataclasses.dataclass(frozen=True)
class ModelError:
    """One infant's error profile for a simulated model.

    Attributes:
        adult_warp: fraction (0–1) of the way from the infant's proportions to adult ones.
        depth_scale: global factor on the camera-frame 3D (scale about the camera centre, which
            a single view cannot see).
        joint_bias_mm: ``[70, 3]`` per-joint bias in the camera frame, mm.
        jitter_mm: per-frame 3D noise std, mm.
        offset_px: ``[2]`` constant 2D offset, px; offset_jitter_px: per-frame 2D noise std, px.
    """

    adult_warp: float
    depth_scale: float
    joint_bias_mm: np.ndarray
    jitter_mm: float
    offset_px: np.ndarray
    offset_jitter_px: float


def sample_model_error(rng: np.random.Generator, bias_mm: float = 12.0) -> ModelError:
    """Draw one infant's error profile (warp 0.25–0.5, depth scale ×0.75–1.35, bias ~``bias_mm``)."""
    return ModelError(
        adult_warp=float(rng.uniform(0.25, 0.5)),
        depth_scale=float(np.exp(rng.uniform(np.log(0.75), np.log(1.35)))),
        joint_bias_mm=rng.normal(0, bias_mm / np.sqrt(3), size=(N_MODEL_KEYPOINTS, 3)),
        jitter_mm=float(rng.uniform(3.0, 6.0)),
        offset_px=rng.normal(0, 2.0, size=2),
        offset_jitter_px=1.0,
    )


def adult_log_scale(log_scale: Float[np.ndarray, " 11"], warp: float) -> Float[np.ndarray, " 11"]:
    """Warp ``[11]`` log-scales ``warp`` of the way toward adult proportions at unchanged overall size."""
    adult = ADULT_LOG_SCALE - ADULT_LOG_SCALE.mean()
    return np.asarray(log_scale, dtype=np.float64) + warp * (adult - (log_scale - np.mean(log_scale)))


def simulate_monocular(
    rng: np.random.Generator,
    pose: BodyPose,
    rig: Rig,
    error: ModelError,
    image_size: tuple[int, int] | None = None,
    keypoints_world: Float[np.ndarray, "frames 308 3"] | None = None,
) -> tuple[Float[np.ndarray, "cams frames 70 3"], Float[np.ndarray, "cams frames 70 3"]]:
    """One model's per-camera output for a recording.

    Args:
        rng: per-recording random generator (per-frame jitter).
        pose: the true body (``T`` frames). rig: ``C`` cameras (the true calibration).
        error: the infant's :class:`ModelError`.
        image_size: ``(w, h)`` for the in-image test (default: each camera's size).
        keypoints_world: ``pose``'s own world keypoints if already computed: used where
            ``error.adult_warp`` is 0 (a model of an adult), whose body is the true one.

    Returns:
        keypoints ``[C, T, 70, 3]`` float32 (x px, y px, confidence 1 inside the image, else 0) and
        keypoints_3d ``[C, T, 70, 3]`` float32 camera-frame mm.
    """
    if error.adult_warp == 0 and keypoints_world is not None:
        kw = np.asarray(keypoints_world, dtype=np.float64)[:, :N_MODEL_KEYPOINTS]
    else:
        warped = adult_log_scale(pose.log_scale, error.adult_warp)
        # same pose and root, adult proportions: re-run FK with the warped bone lengths
        warped_pose = dataclasses.replace(pose, log_scale=warped)
        wpos, wrot = warped_pose.joints()
        kw = _keypoints_world(wpos, wrot, warped, pose.expression)[:, :N_MODEL_KEYPOINTS]  # [T, 70, 3]
    C = len(rig)
    cam = rig.world_to_camera(kw)  # [C, T, 70, 3]
    cam = cam + error.joint_bias_mm + error.jitter_mm * rng.standard_normal(cam.shape)
    cam = cam * error.depth_scale
    K = rig.K
    dist = rig.dist
    px = np.stack([project_camera_frame(cam[c], K[c], dist[c]) for c in range(C)])
    px = px + error.offset_px + error.offset_jitter_px * rng.standard_normal(px.shape)
    conf = np.ones(px.shape[:-1])
    for c, camera in enumerate(rig.cameras):
        conf[c] = np.where(in_image(px[c], image_size or camera.size) & (cam[c, ..., 2] > 0), 1.0, 0.0)
    kp = np.concatenate([px, conf[..., None]], axis=-1).astype(np.float32)
    return kp, cam.astype(np.float32)
