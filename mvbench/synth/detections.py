"""Sapiens-like 2D detections of the synthetic body: projection, self-occlusion, noise, failures.

Per camera, frame and keypoint: the true keypoint projected through the true rig (with
distortion), then pixel noise, a visibility-dependent confidence, dropped detections and a few
gross outliers with mid confidence (left/right swaps and detections on a caregiver's hand), the
failure modes the robust triangulation has to survive.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from jaxtyping import Bool, Float

from mvbench.camera import Rig, project_camera_frame
from mvbench.layouts import LAYOUTS
from mvbench.skeleton import JOINT_INDEX, SCALE_GROUPS, keypoint_definition

HEAD_RADII_MM = np.array([55.0, 65.0, 60.0])  # the head ellipsoid the face points sit on
TORSO_RADIUS_MM = 55.0  # the torso as a capsule from the pelvis to the neck


def project_rig(
    rig: Rig,
    points_world: Float[np.ndarray, "frames joints 3"],
) -> tuple[Float[np.ndarray, "cams frames joints 2"], Bool[np.ndarray, "cams frames joints"]]:
    """``[T, J, 3]`` world mm → pixels ``[C, T, J, 2]`` and ``in_front [C, T, J]`` (camera z > 0)."""
    cam = rig.world_to_camera(points_world)  # [C, T, J, 3], computed once for both outputs
    px = np.stack([project_camera_frame(cam[c], c_.K, c_.dist) for c, c_ in enumerate(rig.cameras)])
    return px, cam[..., 2] > 1.0


def field_radius2(rig: Rig) -> Float[np.ndarray, " cams"]:
    """``[C]`` the largest squared normalised radius ``(x/z)² + (y/z)²`` of each camera's image border
    undistorted (32 points around it; ``inf`` where none undistorts)."""
    out = np.full(len(rig), np.inf)
    s = np.linspace(0.0, 1.0, 9)[:-1]
    for c, camera in enumerate(rig.cameras):
        w, h = camera.size
        border = np.concatenate(
            [
                np.stack([s * w, 0 * s], -1),
                np.stack([w + 0 * s, s * h], -1),
                np.stack([w - s * w, h + 0 * s], -1),
                np.stack([0 * s, h - s * h], -1),
            ]
        )
        with np.errstate(all="ignore"):
            r2 = np.sum(camera.undistort(border) ** 2, axis=-1)
        if np.isfinite(r2).any():
            out[c] = np.nanmax(r2)
    return out


def in_field(
    points_cam: Float[np.ndarray, "cams *batch 3"], radius2: Float[np.ndarray, " cams"], factor: float = 1.2
) -> Bool[np.ndarray, "cams *batch"]:  # noqa: F821 (a jaxtyping shape)
    """``[C, ...]`` True where a camera-frame point (mm) is in front of its camera (z > 1 mm) within
    ``factor`` × the camera's border radius (:func:`field_radius2`): the part of the lens model that
    describes the lens (beyond it, the distortion polynomial folds points back into the image)."""
    x, y, z = (points_cam[..., i] for i in range(3))
    lim = (factor**2 * np.asarray(radius2, dtype=np.float64)).reshape((-1,) + (1,) * (z.ndim - 1))
    with np.errstate(invalid="ignore", over="ignore"):
        return (z > 1.0) & (x * x + y * y <= lim * z * z)


def project_in_field(
    rig: Rig,
    points_world: Float[np.ndarray, "frames joints 3"],
    radius2: Float[np.ndarray, " cams"],
    factor: float = 1.2,
) -> tuple[Float[np.ndarray, "cams frames joints 2"], Bool[np.ndarray, "cams frames joints"]]:
    """:func:`project_rig` for a body that comes close to the cameras, in float32 (ample for
    pixels, half the memory traffic): ``in_field [C, T, J]`` (:func:`in_field`) instead of
    ``in_front``, and NaN pixels where it is False."""
    pts = np.asarray(points_world, dtype=np.float32)
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    cam = np.stack([pts @ f32(c.R).T + f32(c.t) for c in rig.cameras])  # [C, T, J, 3]
    ok = in_field(cam, radius2, factor)
    with np.errstate(
        over="ignore", invalid="ignore", divide="ignore"
    ):  # (points near a camera plane: NaN below)
        px = np.stack(
            [project_camera_frame(cam[c], f32(c_.K), f32(c_.dist)) for c, c_ in enumerate(rig.cameras)]
        )
    px[~ok] = np.nan
    return px, ok


def in_image(px: Float[np.ndarray, "*batch 2"], size: tuple[int, int]) -> Bool[np.ndarray, "*batch"]:
    """``[..., 2]`` px → ``[...]`` True where inside ``[0, w−1] × [0, h−1]`` (NaN → False)."""
    w, h = size
    with np.errstate(invalid="ignore"):
        return (px[..., 0] >= 0) & (px[..., 0] <= w - 1) & (px[..., 1] >= 0) & (px[..., 1] <= h - 1)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Closest distance between segments ``p1→q1`` and ``p2→q2``.

    Points are given as coordinate triples ``(x, y, z)`` of broadcastable arrays (structure of
    arrays: far faster than reducing over a trailing axis of 3).
    """
    d1 = [q - p for p, q in zip(p1, q1)]
    d2 = [q - p for p, q in zip(p2, q2)]
    r = [a - b for a, b in zip(p1, p2)]
    a, e, f, c, b = _dot(d1, d1), _dot(d2, d2), _dot(d2, r), _dot(d1, r), _dot(d1, d2)
    denom = a * e - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-9 * a * e, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    diff = [p1[i] + d1[i] * s - p2[i] - d2[i] * t for i in range(3)]
    return np.sqrt(_dot(diff, diff))


def visibility(
    rig: Rig,
    joint_pos: Float[np.ndarray, "frames bones 3"],
    joint_rot: Float[np.ndarray, "frames bones 3 3"],
    keypoints: Float[np.ndarray, "frames 308 3"],
    log_scale: Float[np.ndarray, " 11"],
    head_by_normals_only: bool = False,
) -> Bool[np.ndarray, "cams frames 308"]:
    """Self-occlusion of the 308 keypoints as seen by each camera.

    Points on the head (face, eyes, ears, nose) are hidden when they lie on the head ellipsoid's
    far side. Every other point is hidden when the line of sight passes through the torso capsule
    (pelvis → neck), or — for points on the torso itself — when it faces away from the camera.

    Args:
        rig: ``C`` cameras. joint_pos ``[T, N_JOINTS, 3]``, joint_rot ``[T, N_JOINTS, 3, 3]``: the
        skeleton's FK output; keypoints ``[T, 308, 3]`` world mm; log_scale ``[11]``.
        head_by_normals_only: the head's points get the ellipsoid test alone, not the torso's too
            (a fifth of the work: for an upright body, whose torso is below its head).

    Returns:
        ``[C, T, 308]`` bool, True = visible.
    """
    joint, offset, _ = keypoint_definition()
    # float32 is plenty for an occlusion test and halves the memory traffic
    centers = np.stack([c.center for c in rig.cameras]).astype(np.float32)  # [C, 3]
    keypoints = np.asarray(keypoints, dtype=np.float32)
    joint_pos = np.asarray(joint_pos, dtype=np.float32)
    cam = [centers[:, i, None, None] for i in range(3)]  # [C, 1, 1] each
    kp = [keypoints[None, :, :, i] for i in range(3)]  # [1, T, K] each
    to_cam = [c - k for c, k in zip(cam, kp)]  # [C, T, K]

    head = JOINT_INDEX["head"]
    on_head = joint == head
    n_head = offset[on_head] / HEAD_RADII_MM**2  # ellipsoid normals in the head frame
    n_world = np.einsum("tij,kj->itk", joint_rot[:, head], n_head).astype(np.float32)  # [3, T, Kh]
    head_vis = _dot(n_world, [v[:, :, on_head] for v in to_cam]) > 0

    if head_by_normals_only:
        body = ~on_head
        vis = np.empty(head_vis.shape[:2] + (len(joint),), dtype=bool)
        vis[:, :, on_head] = head_vis
        vis[:, :, body] = _torso_visibility(
            [c[..., body] for c in to_cam],
            cam,
            [k[..., body] for k in kp],
            keypoints[:, body],
            joint_pos,
            log_scale,
        )
        return vis
    vis = _torso_visibility(to_cam, cam, kp, keypoints, joint_pos, log_scale)
    vis[:, :, on_head] &= head_vis
    return vis


def _torso_visibility(to_cam, cam, kp, keypoints, joint_pos, log_scale) -> np.ndarray:
    """``[C, T, K]`` the torso capsule's part of :func:`visibility` (the arguments as it prepares them)."""
    radius = TORSO_RADIUS_MM * np.exp(log_scale[SCALE_GROUPS.index("torso")])
    a = joint_pos[:, JOINT_INDEX["pelvis"]]  # [T, 3]
    b = joint_pos[:, JOINT_INDEX["neck"]]
    ab = b - a
    u = np.clip(np.einsum("tkd,td->tk", keypoints - a[:, None], ab) / np.sum(ab * ab, -1)[:, None], 0, 1)
    radial = keypoints - (a[:, None] + u[..., None] * ab[:, None])  # [T, K, 3] from the torso axis
    r_len = np.linalg.norm(radial, axis=-1)
    near = r_len < radius + 15.0
    radial_soa = [radial[None, :, :, i] for i in range(3)]
    to_cam_len = np.sqrt(_dot(to_cam, to_cam))
    # points on the axis itself (the neck) face every camera
    faces_cam = _dot(radial_soa, to_cam) >= -0.2 * r_len[None] * to_cam_len
    a_soa = [a[None, :, None, i] for i in range(3)]
    b_soa = [b[None, :, None, i] for i in range(3)]
    hit = _segment_distance(cam, kp, a_soa, b_soa) < radius
    return np.where(near[None], faces_cam, ~hit)


@dataclasses.dataclass(frozen=True)
class DetectionNoise:
    """How :func:`sapiens_detections` corrupts clean projections.

    Attributes:
        noise_px: pixel noise std of visible points, px (occluded points get 2.5×).
        outlier_rate: fraction of detections replaced by gross outliers (confidence 0.5–0.75).
        drop_rate: fraction of dropped detections (half NaN coordinates, half confidence 0).
        conf_visible, conf_hidden: ``(lowest, span)``: the confidence of a visible (occluded)
            point is ``lowest + span · U(0, 1)``.
    """

    noise_px: float = 2.0
    outlier_rate: float = 0.04
    drop_rate: float = 0.03
    conf_visible: tuple[float, float] = (0.7, 0.28)
    conf_hidden: tuple[float, float] = (0.1, 0.4)


def sapiens_detections(
    rng: np.random.Generator,
    clean_px: Float[np.ndarray, "cams frames k 2"],
    visible: Bool[np.ndarray, "cams frames k"],
    in_front: Bool[np.ndarray, "cams frames k"],
    image_size: tuple[int, int],
    noise: DetectionNoise = DetectionNoise(),
    layout: str = "goliath308",
) -> tuple[Float[np.ndarray, "cams frames k 3"], Bool[np.ndarray, "cams frames k"]]:
    """Turn clean projections into Sapiens-like detections.

    Args:
        rng: random generator.
        clean_px: ``[C, T, K, 2]`` true projections, px.
        visible: ``[C, T, K]`` bool from :func:`visibility`; in_front: ``[C, T, K]`` bool.
        image_size: ``(w, h)`` px.
        noise: the pixel noise, outliers, drops and confidences (:class:`DetectionNoise`).
        layout: the keypoints' layout (its left/right swaps are outliers).

    Returns:
        keypoints ``[C, T, K, 3]`` float32 (x px, y px, confidence; NaN coordinates carry
        confidence 0) and outlier ``[C, T, K]`` bool (which detections were corrupted).
    """
    noise_px, conf_visible, conf_hidden = noise.noise_px, noise.conf_visible, noise.conf_hidden
    C, T, K, _ = clean_px.shape
    shape = (C, T, K)
    sigma = np.where(visible, noise_px, 2.5 * noise_px).astype(np.float32)[..., None]
    xy = clean_px + sigma * rng.standard_normal(shape + (2,), dtype=np.float32)
    u = rng.random(shape, dtype=np.float32)
    conf = np.where(visible, conf_visible[0] + conf_visible[1] * u, conf_hidden[0] + conf_hidden[1] * u)

    # gross outliers, drawn only where they happen
    flip = LAYOUTS[layout].flip_permutation
    outlier = rng.random(shape, dtype=np.float32) < noise.outlier_rate
    c, t, k = np.nonzero(outlier)
    n = c.size
    swap = (rng.random(n) < 0.5) & (flip[k] != k)
    hand = _caregiver_hand(rng, clean_px, image_size)  # [C, T, 2]
    wrong = np.where(
        swap[:, None],
        clean_px[c, t, flip[k]] + noise_px * rng.standard_normal((n, 2)),
        hand[c, t] + 8.0 * rng.standard_normal((n, 2)),
    )
    xy[c, t, k] = wrong
    conf[c, t, k] = rng.uniform(0.5, 0.75, n)

    drop = rng.random(shape, dtype=np.float32) < noise.drop_rate
    c, t, k = np.nonzero(drop)
    nan = rng.random(c.size) < 0.5
    xy[c[nan], t[nan], k[nan]] = np.nan
    xy[~in_front] = np.nan
    conf[drop | ~in_front | ~in_image(xy, image_size)] = 0.0
    out = np.empty(shape + (3,), dtype=np.float32)  # in place: a float64 concatenation is 3× the traffic
    out[..., :2] = xy
    out[..., 2] = conf
    return out, outlier


def _caregiver_hand(rng: np.random.Generator, clean_px: np.ndarray, image_size) -> np.ndarray:
    """``[C, T, 2]`` a caregiver's hand in each camera: 250–450 px from the infant, drifting slowly."""
    C, T = clean_px.shape[:2]
    with warnings.catch_warnings():  # a frame with no finite point falls back to the image centre
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmean(clean_px[:, :, :70], axis=2)  # [C, T, 2]
    centre = np.where(np.isfinite(centre), centre, np.array(image_size, dtype=np.float64) / 2)
    tt = np.arange(T)[None, :] / max(T, 1)
    angle = rng.uniform(0, 2 * np.pi, (C, 1)) + rng.uniform(-1.5, 1.5, (C, 1)) * tt
    radius = rng.uniform(250, 450, (C, 1)) + 40 * np.sin(2 * np.pi * (tt * rng.uniform(0.5, 2, (C, 1))))
    return centre + radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)


def bbox_from_keypoints(
    keypoints: Float[np.ndarray, "frames k 3"],
    conf_min: float = 0.3,
    pad_rel: float = 0.1,
    pad_px: float = 8.0,
) -> Float[np.ndarray, "frames 4"]:
    """``[T, K, 3]`` keypoints → ``[T, 4]`` float32 x0 y0 x1 y1 around the confident ones, padded by
    ``pad_rel`` of the box's larger side plus ``pad_px``; NaN for a frame with none."""
    x, y = keypoints[..., 0], keypoints[..., 1]
    ok = (keypoints[..., 2] > conf_min) & ~np.isnan(x) & ~np.isnan(y)  # NaN coordinates carry confidence 0
    # x and y masked by value and reduced along their last axis: ~3× faster than np.min(where=) on [T, K, 2]
    lo = np.stack([np.where(ok, x, np.inf).min(axis=-1), np.where(ok, y, np.inf).min(axis=-1)], axis=-1)
    hi = np.stack([np.where(ok, x, -np.inf).max(axis=-1), np.where(ok, y, -np.inf).max(axis=-1)], axis=-1)
    pad = pad_rel * np.max(hi - lo, axis=-1, keepdims=True) + pad_px
    box = np.concatenate([lo - pad, hi + pad], axis=-1)
    box[~ok.any(axis=1)] = np.nan
    return box.astype(np.float32)
