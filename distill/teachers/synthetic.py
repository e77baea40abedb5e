"""The synthetic teacher: the true body of a synthetic recording, rendered, with a teacher's errors.

For each requested crop: the ground-truth pose (``ground_truth.npz`` + true calibration) is encoded
under the rig, posed with :func:`distill.body.forward` in the camera frame and rasterized into the
crop (:mod:`distill.crop`, :mod:`distill.render`) through the true camera's lens distortion (a
real teacher sees the distorted frame). From the render:

- **segmentation**: body-part classes from each pixel's triangle (dominant skinning joint); the head
  splits into face/neck (anterior) and hair (posterior, top) with the configured class ids;
- **depth**: an affine map ``a·z + b`` of the true depth (relative depth; NaN off the body);
- **normals**: the true normals in the teacher's convention, slightly noisy; **mask**: the silhouette;
- **keypoints**: true projection + Gaussian noise, visibility-dependent confidence, and the
  failure modes of a real 2D teacher: a few keypoints on a **caregiver's hand** (outside the infant
  mask, high confidence), leg keypoints on a **blanket**, and a **low-confidence limb**;
- **mask**: the silhouette dilated by a pixel (a detector's mask), occasionally on someone else;
- **det_score**: mostly confident, occasionally below the gate.

All randomness is keyed by (seed, recording, camera, frame), so a frame's labels do not depend on
the order the loader asks for them (resumed runs see the same labels).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING, Sequence

import numpy as np
from jaxtyping import Float

from distill.config_sections import LossConfig, TeacherConfig
from distill.teachers.base import TeacherLabel
from mvbench import _digest, skeleton

if TYPE_CHECKING:
    from distill.body import BodyRig
    from mvbench.cohort import Recording

# Body-part ids of the synthetic segmentation (face/neck and hair ids come from the config).
BACKGROUND = 0
PART_IDS = {
    "torso": 22,
    "left_upper_arm": 11,
    "left_lower_arm": 7,
    "left_hand": 6,
    "right_upper_arm": 21,
    "right_lower_arm": 17,
    "right_hand": 16,
    "left_upper_leg": 12,
    "left_lower_leg": 8,
    "left_foot": 5,
    "right_upper_leg": 23,
    "right_lower_leg": 18,
    "right_foot": 14,
}
_LIMBS = {  # goliath308 keypoint names per limb (for the low-confidence limb failure)
    "left_arm": ["left_elbow", "left_wrist", "left_olecranon", "left_cubital_fossa"],
    "right_arm": ["right_elbow", "right_wrist", "right_olecranon", "right_cubital_fossa"],
    "left_leg": ["left_knee", "left_ankle", "left_big_toe", "left_small_toe", "left_heel"],
    "right_leg": ["right_knee", "right_ankle", "right_big_toe", "right_small_toe", "right_heel"],
}


def _part_of_joint(name: str) -> str:
    if name in ("pelvis", "spine", "chest") or name.endswith("clavicle"):
        return "torso"
    side = name.split("_", 1)[0]
    for key, part in (
        ("shoulder", "upper_arm"),
        ("elbow", "lower_arm"),
        ("wrist", "hand"),
        ("finger", "hand"),
        ("thumb", "hand"),
        ("hip", "upper_leg"),
        ("knee", "lower_leg"),
        ("ankle", "foot"),
    ):
        if key in name:
            return f"{side}_{part}"
    return name  # neck, head


def vertex_classes(rig: BodyRig, face_neck_class: int, hair_class: int) -> np.ndarray:
    """``[V]`` int32 segmentation class of each rig vertex (dominant skinning joint; head split
    into face/neck in front of the head joint and hair behind/above it)."""
    from distill.body import rest_joints

    sidx = np.asarray(rig.skin_indices)
    sw = np.asarray(rig.skin_weights)
    joint = sidx[np.arange(len(sidx)), np.argmax(sw, axis=1)]
    names = skeleton.JOINT_NAMES if len(rig.parents) == skeleton.N_JOINTS else None
    cls = np.full(len(joint), PART_IDS["torso"], np.int32)
    if names is None:
        return cls
    J_rest = np.asarray(rest_joints(rig))
    head = skeleton.JOINT_INDEX["head"]
    rel = np.asarray(rig.template) - J_rest[head]
    for j, name in enumerate(names):
        part = _part_of_joint(name)
        sel = joint == j
        if part == "neck":
            cls[sel] = face_neck_class
        elif part == "head":
            front = (rel[:, 2] > 15.0) & (rel[:, 1] < 35.0)
            cls[sel & front] = face_neck_class
            cls[sel & ~front] = hair_class
        else:
            cls[sel] = PART_IDS[part]
    return cls


def _frame_rng(seed: int, key: str, camera: str, frame: int) -> np.random.Generator:
    return np.random.default_rng([seed, _digest.seed(f"{key}|{camera}"), int(frame)])


@functools.partial(__import__("jax").jit, static_argnames=("size", "patch"))
def _render(rig, params, K, K_full, dist, size: tuple[int, int], patch: int):
    """``(depth, normals, triangle, mask, keypoints [308,3], keypoints uv [308,2])`` of the posed rig
    in the crop, through the lens."""
    from distill.body import forward
    from distill.render import project, rasterize

    out = forward(rig, params)
    r = rasterize(out.vertices, rig.faces, K, size, patch=patch, lens=(K_full, dist))
    uv, _ = project(out.keypoints, K, lens=(K_full, dist))
    return r.depth, r.normals, r.triangle, r.mask, out.keypoints, uv


@dataclasses.dataclass(frozen=True)
class _TrueRender:
    """The true body rendered into one crop (:func:`_render`'s outputs as numpy arrays).

    Attributes:
        depth: ``[H,W]`` camera z, mm (0 off the body).
        normals: ``[H,W,3]`` unit normals, camera frame (0 off the body).
        triangle: ``[H,W]`` triangle id (−1 off the body).
        mask: ``[H,W]`` bool silhouette.
        keypoints: ``[308,3]`` the posed keypoints, camera frame, mm.
        uv: ``[308,2]`` their projection into the crop (through the lens), crop px, float64.
    """

    depth: np.ndarray
    normals: np.ndarray
    triangle: np.ndarray
    mask: np.ndarray
    keypoints: np.ndarray
    uv: np.ndarray


class SyntheticTeacher:
    """Teacher over a synthetic cohort (module docstring).

    Args:
        rig: the body rig to render the truth with (same topology as the student's).
        config: the noise and failure-mode rates (the trainer's ``[teacher]`` section).
        loss: the ``[loss]`` section: the segmentation ids given to face/neck and hair (the first of
            each list), the normals' convention and the rasterizer patch.
    """

    fixed_crop = False

    def __init__(self, rig: BodyRig, config: TeacherConfig | None = None, loss: LossConfig | None = None):
        self.rig = rig
        self.config = config or TeacherConfig()
        self.loss = loss or LossConfig()
        self.name = "synthetic"
        self._face_neck = int(self.loss.face_neck_classes[0]) if self.loss.face_neck_classes else 3
        self._hair = int(self.loss.hair_classes[0]) if self.loss.hair_classes else 4
        self._vclass = vertex_classes(rig, self._face_neck, self._hair)
        self._fclass = self._vclass[np.asarray(rig.faces)[:, 0]]
        self._limbs = {k: joint_set_names(v) for k, v in _LIMBS.items()}
        self._legs = np.concatenate([self._limbs["left_leg"], self._limbs["right_leg"]])
        self._hands = {
            s: np.array(
                [
                    i
                    for i, n in enumerate(_goliath())
                    if n.startswith(f"{s}_") and any(f in n for f in ("thumb", "finger"))
                ]
            )
            for s in ("left", "right")
        }

    def label(
        self,
        recording: Recording,
        camera: str,
        frame_index: int,
        bbox: Float[np.ndarray, "4"],
        crop_hw: tuple[int, int],
    ) -> TeacherLabel | None:
        from distill.crop import CropCamera
        from distill.truth import true_camera, true_params

        z, valid = true_params(self.rig, recording, camera, [frame_index])
        if not valid[0]:
            return None
        cam = true_camera(recording, camera)
        crop = CropCamera.from_bbox(np.asarray(bbox, np.float64), np.asarray(cam.K), size=tuple(crop_hw))
        from mvbench.lens import pad_dist

        depth, normals, tri, mask, kp3d, uv = (
            np.asarray(a)
            for a in _render(
                self.rig,
                np.asarray(z[0], np.float32),
                np.asarray(crop.K, np.float32),
                np.asarray(cam.K, np.float32),
                np.asarray(pad_dist(np.asarray(cam.dist, np.float64)), np.float32),
                size=tuple(int(v) for v in crop_hw),
                patch=int(self.loss.render_patch),
            )
        )
        truth = _TrueRender(depth, normals, tri, mask, kp3d, uv.astype(np.float64))
        rng = _frame_rng(self.config.seed, recording.id, camera, frame_index)
        return self._corrupt(rng, crop, cam, truth, np.asarray(bbox, np.float32))

    def _corrupt(
        self, rng: np.random.Generator, crop, cam, truth: _TrueRender, bbox: np.ndarray
    ) -> TeacherLabel:
        """The teacher's label of the true render: noise and failure modes drawn from ``rng``
        (module docstring); ``crop`` the crop camera, ``cam`` the true full camera."""
        c = self.config
        depth, normals, tri, mask, kp3d, uv = (
            truth.depth,
            truth.normals,
            truth.triangle,
            truth.mask,
            truth.keypoints,
            truth.uv,
        )
        H, W = depth.shape
        px_per_full = float(crop.K[0, 0] / cam.K[0, 0])
        seg = np.where(tri >= 0, self._fclass[np.clip(tri, 0, None)], BACKGROUND).astype(np.int32)
        # relative depth: affine map of camera z
        a = rng.uniform(*c.depth_scale_range)
        b = rng.uniform(-0.5, 0.5) * float(np.nanmedian(np.where(mask, depth, np.nan))) if mask.any() else 0.0
        rel_depth = np.where(mask, a * depth + b, np.nan).astype(np.float32)
        T = np.asarray(self.loss.normal_transform, np.float64)
        n = normals @ T.T + rng.normal(0, 0.03, normals.shape)
        n = np.where(mask[..., None], n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9), 0.0)
        # keypoints: projection (through the lens), visibility from the depth buffer, noise
        ix = np.clip(np.round(uv[:, 0]).astype(int), 0, W - 1)
        iy = np.clip(np.round(uv[:, 1]).astype(int), 0, H - 1)
        inside = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < H - 0.5)
        zbuf = depth[iy, ix]
        visible = inside & mask[iy, ix] & (kp3d[:, 2] <= zbuf + 20.0)
        sigma = c.kpt_noise_px * px_per_full * np.where(visible, 1.0, 2.5)
        kp = uv + rng.normal(size=uv.shape) * sigma[:, None]
        conf = np.where(visible, rng.uniform(0.6, 1.0, len(uv)), rng.uniform(0.15, 0.55, len(uv)))
        conf[70:] *= 0.9
        conf[~inside] = 0.0
        ys, xs = np.nonzero(mask)
        if rng.random() < c.caregiver_hand_rate:
            # a caregiver's hand near the infant: one hand's finger keypoints land off the body
            side = "left" if rng.random() < 0.5 else "right"
            idx = self._hands[side]
            spot = _off_mask_point(rng, mask)
            kp[idx] = spot + rng.normal(0, 2.0 * max(px_per_full, 0.5) + 1.0, (len(idx), 2))
            conf[idx] = rng.uniform(0.8, 0.95, len(idx))
        if rng.random() < c.blanket_rate:
            # leg keypoints snapped onto a blanket fold beside the legs
            idx = self._legs[rng.random(len(self._legs)) < 0.6]
            kp[idx] += rng.uniform(0.12, 0.25) * np.array([W, H]) * rng.choice([-1, 1], 2)
            conf[idx] = rng.uniform(0.5, 0.8, len(idx))
        if rng.random() < c.low_conf_limb_rate:
            idx = self._limbs[rng.choice(list(self._limbs))]
            conf[idx] = rng.uniform(0.05, 0.3, len(idx))
            kp[idx] += rng.normal(0, 4.0 * sigma[idx, None] + 1.0, (len(idx), 2))
        keypoints = np.concatenate([kp, conf[:, None]], 1).astype(np.float32)
        det = rng.uniform(0.05, 0.45) if rng.random() < c.low_det_rate else rng.uniform(0.6, 0.99)
        det_mask = _dilate(mask, 1)
        if rng.random() < c.wrong_mask_rate:
            # the detector's mask is on someone else (a caregiver): it misses the infant
            det_mask = np.roll(det_mask, (H // 2, W // 2), axis=(0, 1)) & ~mask
        full_box = _mask_box_full(xs, ys, crop)
        w_img, h_img = cam.size
        edge = bool(
            full_box is not None
            and (full_box[0] <= 1 or full_box[1] <= 1 or full_box[2] >= w_img - 2 or full_box[3] >= h_img - 2)
        )
        return TeacherLabel(
            keypoints=keypoints,
            depth=rel_depth,
            normals=n.astype(np.float32),
            segmentation=seg,
            mask=det_mask.astype(bool),
            det_score=float(det),
            bbox=bbox,
            mask_area_px=float(mask.sum()) / px_per_full**2,
            touches_edge=edge,
        )


def _goliath() -> tuple[str, ...]:
    from mvbench.layouts import LAYOUTS

    return LAYOUTS["goliath308"].keypoints


def joint_set_names(names: Sequence[str]) -> np.ndarray:
    idx = {n: i for i, n in enumerate(_goliath())}
    return np.array([idx[n] for n in names], dtype=np.int64)


def _off_mask_point(rng, mask: np.ndarray) -> np.ndarray:
    """A random pixel of the crop outside the (dilated) infant mask; the crop corner if none."""
    H, W = mask.shape
    cand = np.argwhere(~_dilate(mask, 3))
    if len(cand) == 0:
        return np.array([0.0, 0.0])
    y, x = cand[rng.integers(len(cand))]
    return np.array([float(x), float(y)])


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    from scipy.ndimage import binary_dilation

    return binary_dilation(mask, iterations=r)


def _mask_box_full(xs, ys, crop):
    if len(xs) == 0:
        return None
    corners = crop.to_full(np.array([[xs.min(), ys.min()], [xs.max(), ys.max()]], np.float64))
    return corners.ravel()
