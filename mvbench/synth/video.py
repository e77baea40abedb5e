"""Cheap videos of the synthetic infant (``mvbench synth --videos``): what a 2D model sees.

Each camera of a recording gets ``videos/<camera>.mp4`` (mp4v, the session's fps, the calibration's
image size): a shaded mat on the floor plane (world z = 0) and the infant as projected capsules —
torso, limbs, neck — and a head disc, with a caregiver (where the recording has one) as capsules in
clothes' colours, all drawn far to near (painter's order across both bodies) with OpenCV, each shaded
by its distance to the camera with a lighter core line for a rounded look. Projection uses the full
lens model (:meth:`mvbench.camera.Rig.project`), so the drawn body lines up with the ground truth
keypoints to the accuracy of the capsule model. Not a photorealistic renderer: it gives the 2D
pipeline (decoding, boxes, crops) real frames to run on.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from jaxtyping import Float, UInt8

from mvbench.cohort import load_cohort
from mvbench.video import write_video
from mvbench.synth.truth import load_ground_truth

if TYPE_CHECKING:
    from mvbench.camera import Camera

# (goliath308 keypoint a, keypoint b, radius mm, BGR colour); 69 neck, 41/62 the right/left wrists
_SEGMENTS = [
    (69, "pelvis", 55.0, (150, 170, 215)),
    (5, 6, 35.0, (150, 170, 215)),
    (9, 10, 40.0, (150, 170, 215)),
    (5, 7, 20.0, (140, 165, 210)),
    (7, 62, 16.0, (135, 160, 205)),
    (6, 8, 20.0, (140, 165, 210)),
    (8, 41, 16.0, (135, 160, 205)),
    (9, 11, 28.0, (200, 170, 120)),
    (11, 13, 22.0, (195, 165, 115)),
    (10, 12, 28.0, (200, 170, 120)),
    (12, 14, 22.0, (195, 165, 115)),
    (69, 0, 22.0, (150, 175, 220)),
]
_HEAD_RADIUS_MM = 60.0
_HEAD_COLOUR = (160, 185, 230)
# the caregiver's capsules (mvbench.synth.caregiver.CAPSULES, in its order): shirt, skin, trousers
_SHIRT, _SKIN, _TROUSERS = (150, 105, 70), (125, 150, 190), (80, 70, 75)
_CAREGIVER_COLOURS = [_SHIRT, _SKIN, *(2 * [_SHIRT, _SKIN, _SKIN, _TROUSERS, _TROUSERS])]
_MAT_MM = (-700.0, 700.0, -500.0, 500.0)
_MAT_COLOUR = np.array([120.0, 150.0, 95.0])


def _infant_parts(kw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``kw [T, 308, 3]`` → the infant's parts: ends ``a, b [T, S + 1, 3]`` (world mm; the last, the
    head, a disc: ``a = b``), radii ``[S + 1]`` mm and BGR colours ``[S + 1, 3]``."""
    pelvis = 0.5 * (kw[:, 9] + kw[:, 10])
    pick = lambda i: pelvis if i == "pelvis" else kw[:, i]  # noqa: E731
    head = 0.5 * (kw[:, 3] + kw[:, 4])
    a = np.stack([pick(s[0]) for s in _SEGMENTS] + [head], axis=1)
    b = np.stack([pick(s[1]) for s in _SEGMENTS] + [head], axis=1)
    radius = np.array([s[2] for s in _SEGMENTS] + [_HEAD_RADIUS_MM])
    return a, b, radius, np.array([s[3] for s in _SEGMENTS] + [_HEAD_COLOUR], np.float64)


def _caregiver_parts(kw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The caregiver's capsules (``kw [T, 308, 3]``), as :func:`_infant_parts` gives the infant's."""
    from mvbench.synth.caregiver import capsule_ends

    a, b, radius = capsule_ends(kw)
    return a, b, radius, np.array(_CAREGIVER_COLOURS, np.float64)


def render_camera(
    camera: Camera,
    keypoints_world: Float[np.ndarray, "frames 308 3"],
    image_size: tuple[int, int],
    caregiver: Float[np.ndarray, "frames 308 3"] | None = None,
) -> UInt8[np.ndarray, "frames h w 3"]:
    """``[T, H, W, 3]`` uint8 BGR frames of one camera (the module's drawing): the infant from its
    world keypoints ``[T, 308, 3]`` mm and, if given, the caregiver from its own, in one painter's order."""
    import cv2

    W, H = image_size
    parts = [_infant_parts(np.asarray(keypoints_world, np.float64))]
    if caregiver is not None:
        parts.append(_caregiver_parts(np.asarray(caregiver, np.float64)))
    a, b = (np.concatenate([p[i] for p in parts], axis=1) for i in (0, 1))
    radius, colours = (np.concatenate([p[i] for p in parts]) for i in (2, 3))
    disc = np.all(a == b, axis=(0, 2))  # a part drawn as a disc (a head), not a capsule
    T, S = a.shape[:2]
    pts = np.concatenate([a, b], axis=1)  # [T, 2S, 3]
    cam = pts @ camera.R.T + camera.t
    px = camera.project(pts.reshape(-1, 3)).reshape(T, -1, 2)
    # ends behind the camera, or projected far outside the image (where the lens polynomial no
    # longer describes the lens, and pixel coordinates overflow OpenCV's ints), are not drawn
    with np.errstate(invalid="ignore"):
        drawable = (cam[..., 2] > 1) & np.all(np.abs(px - np.array([W, H]) / 2) < 2 * max(W, H), axis=-1)
    z = np.maximum(cam[..., 2], 1.0)
    fx = camera.K[0, 0]
    r_px = fx * np.concatenate([radius, radius])[None] / z  # [T, 2S]
    depth = 0.5 * (z[:, :S] + z[:, S:])  # [T, S]
    zmin, zmax = float(depth.min()), float(depth.max()) + 1e-6
    shade = 1.05 - 0.35 * (depth - zmin) / (zmax - zmin)
    backdrop = _mat_backdrop(camera, W, H)
    frames = np.empty((T, H, W, 3), np.uint8)
    for t in range(T):
        img = backdrop.copy()
        for s in np.argsort(-depth[t]):  # far to near
            col = np.clip(colours[s] * shade[t, s], 0, 255)
            p, q = px[t, s], px[t, S + s]
            if not (drawable[t, s] and drawable[t, S + s]):
                continue
            if not disc[s]:
                r = 0.5 * (r_px[t, s] + r_px[t, S + s])
                pi, qi = tuple(np.rint(p).astype(int)), tuple(np.rint(q).astype(int))
                cv2.line(img, pi, qi, tuple(float(v) for v in 0.75 * col), max(int(2 * r), 1), cv2.LINE_AA)
                cv2.line(img, pi, qi, tuple(float(v) for v in col), max(int(1.2 * r), 1), cv2.LINE_AA)
            else:
                ci, r = tuple(np.rint(p).astype(int)), max(int(r_px[t, s]), 1)
                cv2.circle(img, ci, r, tuple(float(v) for v in 0.75 * col), -1, cv2.LINE_AA)
                cv2.circle(
                    img,
                    (ci[0] - r // 5, ci[1] - r // 5),
                    max(int(0.7 * r), 1),
                    tuple(float(v) for v in col),
                    -1,
                    cv2.LINE_AA,
                )
        frames[t] = img
    return frames


def _mat_backdrop(camera: Camera, W: int, H: int) -> UInt8[np.ndarray, "h w 3"]:
    """The floor and the mat (a grid of quads, lit a little brighter towards the camera)."""
    import cv2

    mx0, mx1, my0, my1 = _MAT_MM
    gx, gy = np.meshgrid(np.linspace(mx0, mx1, 15), np.linspace(my0, my1, 11))
    mat_world = np.stack([gx, gy, np.zeros_like(gx)], axis=-1)
    mat_px = camera.project(mat_world.reshape(-1, 3)).reshape(gx.shape + (2,))
    mat_cam_z = (mat_world.reshape(-1, 3) @ camera.R.T + camera.t)[:, 2].reshape(gx.shape)
    backdrop = np.full((H, W, 3), 60, np.uint8)
    zq = 0.25 * (mat_cam_z[:-1, :-1] + mat_cam_z[1:, :-1] + mat_cam_z[:-1, 1:] + mat_cam_z[1:, 1:])
    lit = 1.1 - 0.3 * (zq - zq.min()) / (np.ptp(zq) + 1e-6)
    for i in range(gx.shape[0] - 1):
        for j in range(gx.shape[1] - 1):
            quad = np.array([mat_px[i, j], mat_px[i, j + 1], mat_px[i + 1, j + 1], mat_px[i + 1, j]])
            if np.all(mat_cam_z[i : i + 2, j : j + 2] > 1) and np.isfinite(quad).all():
                checker = 0.92 if (i + j) % 2 else 1.0
                cv2.fillConvexPoly(
                    backdrop,
                    np.rint(quad * 16).astype(np.int32),
                    tuple(float(v) for v in np.clip(_MAT_COLOUR * lit[i, j] * checker, 0, 255)),
                    lineType=cv2.LINE_AA,
                    shift=4,
                )
    return backdrop


def render_cohort_videos(cohort_path: str | Path, on_recording: Callable[[str], None] | None = None) -> int:
    """Write ``videos/<camera>.mp4`` for every recording of a synthetic cohort (from its
    ``ground_truth.npz`` and calibration). Returns the number of videos written."""
    cohort = load_cohort(cohort_path)
    n = 0
    for rec in cohort.recordings:
        gt = load_ground_truth(rec.ground_truth_path)
        kw, caregiver = gt["keypoints_3d"], gt.get("caregiver_keypoints_3d")
        rig = rec.session.rig()
        for cam in rig.cameras:
            frames = render_camera(cam, kw, tuple(cam.size), caregiver)
            write_video(rec.video_path(cam.name), frames, rec.session.fps, codec="mp4v")
            n += 1
        if on_recording is not None:
            on_recording(rec.id)
    return n
