"""One synthetic recording's arrays: each camera's detections of the infant (and of a caregiver
where one is in view), the simulated model's output, and the ground truth.

Without a caregiver a source holds one person per frame (``[T, J, 3]``). With one, the sources hold
both people in the several-people form (``[T, 2, J, 3]``, an empty slot NaN with confidence 0), in
an order drawn per camera and frame; the caregiver is detected only in the camera-frames where it is
in view (:func:`mvbench.synth.people.in_view`) and more confidently than the infant (its keypoints
outside the image with confidence 0, as the infant's; those behind a camera or far outside its
field of view NaN); the infant's
keypoints behind the caregiver's body count as occluded; and in 6 % of the camera-frames in which
the caregiver is in view, the infant is missed altogether (runs of 1–5 frames). The infant's own
draws (pixel noise, outliers, drops, the model's jitter) come from the same streams either way, so
a caregiver recording's infant detections differ from the caregiver-free ones only where the
caregiver hides it (noise ×2.5 and a lower confidence, as for self-occlusion) or it is missed.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from mvbench.camera import Rig
from mvbench.keypoints import KeypointSet
from mvbench.skeleton import BodyPose, keypoints_world
from mvbench.synth.caregiver import capsule_ends, sample_caregiver_motion
from mvbench.synth.config import SynthConfig
from mvbench.synth.detections import (
    DetectionNoise,
    bbox_from_keypoints,
    field_radius2,
    in_field,
    project_in_field,
    project_rig,
    sapiens_detections,
    visibility,
)
from mvbench.synth.models import ModelError, simulate_monocular
from mvbench.synth.people import arrange_slots, fill_slots, in_view, occluded_by_capsules, whole_person_misses
from mvbench.synth.truth import POSE_KEYS

REFERENCE_SOURCE = "sapiens"
MODEL_SOURCE = "sam3d-sim"
INFANT_MISS_RATE = 0.06  # the infant missed altogether, of the camera-frames with the caregiver in view
# the caregiver's keypoint confidences, visible 0.9 + 0.09·U and occluded 0.7 + 0.2·U (the infant's:
# 0.7 + 0.28·U and 0.1 + 0.4·U): an adult body is what the detector knows best, even the back of its head
CAREGIVER_CONF = (0.9, 0.09)
CAREGIVER_HIDDEN_CONF = (0.7, 0.2)
# the simulated model's person scores per camera and frame (its keypoints' confidences with a caregiver)
MODEL_SCORE_INFANT = (0.55, 0.8)
MODEL_SCORE_CAREGIVER = (0.85, 0.99)
FIELD_FACTOR = 1.2  # the caregiver's points beyond 1.2 × a camera's border radius are not seen (NaN)

Draws = Callable[[str], np.random.Generator]  # a random stream by purpose


@dataclasses.dataclass(frozen=True)
class Caregiver:
    """Who the caregiver of a subject's recordings is: ``log_scale [11]`` (adult proportions) and the
    simulated model's error profile on it."""

    log_scale: np.ndarray
    model_error: ModelError


@dataclasses.dataclass
class RecordingArrays:
    """What one recording's files hold: ``sources`` maps a source name to its per-camera keypoint
    sets (in the rig's order); ``truth`` the ``ground_truth.npz`` members and ``deflate`` the ones
    stored compressed."""

    sources: dict[str, list[KeypointSet]]
    truth: dict[str, np.ndarray]
    deflate: tuple[str, ...]


def simulate_recording(
    config: SynthConfig,
    rig: Rig,
    pose: BodyPose,
    draws: Draws,
    model_error: ModelError | None,
    caregiver: Caregiver | None = None,
) -> RecordingArrays:
    """The arrays of one recording (see the module docstring).

    Args:
        config: the cohort's settings. rig: the true rig (``C`` cameras). pose: the infant (``T`` frames).
        draws: the recording's random streams by purpose: ``sapiens`` and ``model`` (the infant's),
            ``caregiver_motion``, ``caregiver_sapiens``, ``caregiver_model``, ``model_scores`` (the
            model's confidences) and ``people_<source>`` (slot order and whole-person misses), the
            others only with a caregiver.
        model_error: the infant's profile for the simulated model, or None for no model source
            (a training recording).
        caregiver: a caregiver in the recording, or None.
    """
    T = config.frames
    frame_index = np.arange(T, dtype=np.int64)
    pos, rot = pose.joints()
    kw = keypoints_world(pos, rot, pose.log_scale, pose.expression)  # [T, 308, 3]
    clean_px, in_front = project_rig(rig, kw)
    visible = visibility(rig, pos, rot, kw, pose.log_scale)
    truth = dict(
        frame_index=frame_index,  # keypoints_3d (kw) is not stored: load_ground_truth recomputes it
        root_R=pose.root_R,
        root_t=pose.root_t,
        joint_rotvec=pose.joint_rotvec,
        log_scale=pose.log_scale,
        expression=pose.expression,
        cameras=np.array(rig.names),
    )
    # masks: ~2 MB per 400 frames × 8 cameras, ~0.1 MB deflated; joint_rotvec: half its angles are 0
    # (joints that do not move), 0.47 → 0.25 MB per 400 frames; the other members barely shrink
    deflate = ("visibility", "sapiens_outlier", "joint_rotvec")
    scene = None if caregiver is None else _caregiver_scene(config, rig, pose, kw, draws, caregiver)
    if scene is not None:
        visible = visible & ~scene["hidden"]
    noise = DetectionNoise(config.noise_px, config.outlier_rate, config.drop_rate)
    sapiens, outlier = sapiens_detections(
        draws("sapiens"), clean_px, visible, in_front, config.image_size, noise
    )
    truth.update(visibility=visible, sapiens_outlier=outlier)
    model = None if model_error is None else simulate_monocular(draws("model"), pose, rig, model_error)
    if scene is None:
        sources = {REFERENCE_SOURCE: _keypoint_sets(sapiens, frame_index, "goliath308")}
        if model is not None:
            sources[MODEL_SOURCE] = _keypoint_sets(model[0], frame_index, "mhr70", model[1])
        return RecordingArrays(sources, truth, deflate)

    present = scene["in_view"]
    cg_noise = dataclasses.replace(
        noise,
        outlier_rate=config.outlier_rate / 2,
        conf_visible=CAREGIVER_CONF,
        conf_hidden=CAREGIVER_HIDDEN_CONF,
    )
    cg_sapiens, _ = sapiens_detections(
        draws("caregiver_sapiens"),
        scene["px"],
        scene["visible"],
        scene["in_front"],
        config.image_size,
        cg_noise,
    )
    people = {REFERENCE_SOURCE: ([sapiens, cg_sapiens], None, "goliath308")}
    if model is not None:
        with np.errstate(over="ignore", invalid="ignore"):  # its points far off-axis are dropped just below
            cg_model = simulate_monocular(
                draws("caregiver_model"),
                scene["pose"],
                rig,
                caregiver.model_error,
                keypoints_world=scene["keypoints"],
            )
        outside = ~in_field(cg_model[1], scene["field_radius2"], FIELD_FACTOR)
        cg_model[0][outside] = np.nan
        cg_model[0][..., 2][outside] = 0.0
        conf_rng = draws("model_scores")
        infant_kp = _scored(conf_rng, model[0], MODEL_SCORE_INFANT, scene["hidden"][..., : model[0].shape[2]])
        cg_kp = _scored(conf_rng, cg_model[0], MODEL_SCORE_CAREGIVER, None)
        people[MODEL_SOURCE] = ([infant_kp, cg_kp], [model[1], cg_model[1]], "mhr70")
    sources = {}
    for name, (kps, kps_3d, layout) in people.items():
        rng = draws(f"people_{name}")
        missed = whole_person_misses(rng, present.shape, INFANT_MISS_RATE) & present
        identity = arrange_slots(rng, np.stack([~missed, present], axis=-1))
        slots_3d = None if kps_3d is None else fill_slots(identity, kps_3d, empty_conf=False)
        sources[name] = _keypoint_sets(fill_slots(identity, kps), frame_index, layout, slots_3d)
        truth[f"identity_{name}"] = identity
    cg = scene["pose"]
    truth.update({f"caregiver_{k}": getattr(cg, k) for k in POSE_KEYS})
    truth.update(caregiver_in_view=present, occluded_by_caregiver=scene["hidden"])
    # (the caregiver's joint_rotvec is not deflated: every joint of it moves, its floats barely shrink)
    deflate = deflate + ("occluded_by_caregiver", *(f"identity_{name}" for name in sources))
    return RecordingArrays(sources, truth, deflate)


def _caregiver_scene(
    config: SynthConfig, rig: Rig, pose: BodyPose, kw: np.ndarray, draws: Draws, caregiver: Caregiver
) -> dict:
    """The caregiver's pose and its true projections, self-visibility, presence per camera and
    frame, and the infant's keypoints it hides."""
    cg = sample_caregiver_motion(
        draws("caregiver_motion"), pose, config.frames, config.fps, caregiver.log_scale, infant_keypoints=kw
    )
    pos, rot = cg.joints()
    ckw = keypoints_world(pos, rot, cg.log_scale, cg.expression)
    radius2 = field_radius2(rig)
    px, front = project_in_field(rig, ckw, radius2, FIELD_FACTOR)
    centers = np.stack([c.center for c in rig.cameras])
    return dict(
        pose=cg,
        keypoints=ckw,
        px=px,
        in_front=front,
        field_radius2=radius2,
        visible=visibility(rig, pos, rot, ckw, cg.log_scale, head_by_normals_only=True),
        in_view=in_view(px, front, config.image_size),
        hidden=occluded_by_capsules(centers, kw, *capsule_ends(ckw)),
    )


def _scored(
    rng: np.random.Generator, kp: np.ndarray, score: tuple[float, float], hidden: np.ndarray | None
) -> np.ndarray:
    """A simulated model's ``[C, T, K, 3]`` keypoints with graded confidences: a person score per
    camera and frame (uniform in ``score``) ± 0.03 per keypoint, halved where ``hidden``; 0 stays 0."""
    C, T, K, _ = kp.shape
    conf = rng.uniform(*score, size=(C, T, 1)) + 0.03 * rng.standard_normal((C, T, K))
    if hidden is not None:
        conf = np.where(hidden, 0.5 * conf, conf)
    out = kp.copy()
    out[..., 2] = np.where(kp[..., 2] > 0, np.clip(conf, 0.01, 1.0), 0.0)
    return out


def _keypoint_sets(
    kp: np.ndarray, frame_index: np.ndarray, layout: str, kp_3d: np.ndarray | None = None
) -> list[KeypointSet]:
    """Per camera of ``kp`` ``[C, T, (P,) K, 3]``: a :class:`KeypointSet` with boxes around the
    confident keypoints of each person."""
    sets = []
    for c in range(kp.shape[0]):
        k = kp[c]
        box = bbox_from_keypoints(k.reshape(-1, *k.shape[-2:])).reshape(k.shape[:-2] + (4,))
        sets.append(KeypointSet(k, frame_index, layout, None if kp_3d is None else kp_3d[c], bbox=box))
    return sets
