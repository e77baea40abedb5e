"""Two people in a recording's detections: the infant hidden by the caregiver's body, the
caregiver's presence per camera, the infant missed as a whole person, slots in random order.

A detector reports a person where enough of its body is in the image: :func:`in_view` counts the
24 main body keypoints (:data:`MAIN_KEYPOINTS`: head, shoulders, elbows, wrists, hips, knees,
ankles, feet, neck) that project inside the image in front of the camera. A person's slot in a
camera's frame is filled where it is detected, in an order drawn afresh per camera and frame
(:func:`arrange_slots`), so the slot carries no identity; the ground truth says whose each slot is.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Float, Int

from mvbench.layouts import LAYOUTS
from mvbench.synth.detections import _segment_distance, in_image

_G = LAYOUTS["goliath308"].index
MAIN_KEYPOINTS = np.array([*range(21), _G["left_wrist"], _G["right_wrist"], _G["neck"]])
MIN_MAIN_IN_VIEW = 6  # main keypoints in the image for a person to be detected
MISS_RUN_FRAMES = (1, 5)  # a whole-person miss lasts 1–5 frames (uniform)
# the groups of goliath308 keypoints culled together in the occlusion test: the face and head
# (~7 cm around the head), the rest of the body
_OCCLUSION_GROUPS = (np.array([*range(5), *range(70, 308)]), np.arange(5, 70))


def in_view(
    px: Float[np.ndarray, "cams frames k 2"],
    in_front: Bool[np.ndarray, "cams frames k"],
    image_size: tuple[int, int],
    min_points: int = MIN_MAIN_IN_VIEW,
) -> Bool[np.ndarray, "cams frames"]:
    """``[C, T]`` whether a body is detectable: at least ``min_points`` of its :data:`MAIN_KEYPOINTS`
    (of ``px [C, T, 308, 2]``, true projections) inside the image and in front of the camera."""
    inside = in_image(px[:, :, MAIN_KEYPOINTS], image_size) & in_front[:, :, MAIN_KEYPOINTS]
    return inside.sum(-1) >= min_points


def occluded_by_capsules(
    centers: Float[np.ndarray, "cams 3"],
    points: Float[np.ndarray, "frames k 3"],
    a: Float[np.ndarray, "frames caps 3"],
    b: Float[np.ndarray, "frames caps 3"],
    radius: Float[np.ndarray, " caps"],
) -> Bool[np.ndarray, "cams frames k"]:
    """``[C, T, K]`` True where the line of sight from a camera to a point passes through one of
    another body's capsules (segment ``a → b``, ``radius`` mm): hidden behind that body.

    The points are goliath308 keypoints (``K = 308``). A capsule is tested against a group of
    points (the head's, the rest of the body's) only where it comes within the group's radius of
    the sight line to the group's centre: every sight line to a point of the group lies within that
    radius of it, so the cull never drops a hit.
    """
    centers = np.asarray(centers, dtype=np.float32)
    points = np.asarray(points, dtype=np.float32)
    a, b = np.asarray(a, dtype=np.float32), np.asarray(b, dtype=np.float32)
    C, (T, K, _) = len(centers), points.shape
    hidden = np.zeros((C, T, K), dtype=bool)
    soa = lambda x: [x[..., i] for i in range(3)]  # noqa: E731 - structure of arrays (see _segment_distance)
    cam = soa(centers[:, None])  # [C, 1]
    for group in _OCCLUSION_GROUPS:
        pts = points[:, group]
        mid = 0.5 * (pts.min(1) + pts.max(1))  # [T, 3]
        reach = np.sqrt(np.max(np.sum((pts - mid[:, None]) ** 2, -1), 1))  # [T]
        for s in range(a.shape[1]):
            near = _segment_distance(cam, soa(mid[None]), soa(a[None, :, s]), soa(b[None, :, s]))  # [C, T]
            c, t = np.nonzero(near < reach[None] + radius[s])
            if c.size == 0:
                continue
            d = _segment_distance(
                soa(centers[c, None]), soa(pts[t]), soa(a[t, s][:, None]), soa(b[t, s][:, None])
            )
            hidden[c[:, None], t[:, None], group[None]] |= d < radius[s]
    return hidden


def whole_person_misses(
    rng: np.random.Generator,
    shape: tuple[int, int],
    rate: float,
    run_frames: tuple[int, int] = MISS_RUN_FRAMES,
) -> Bool[np.ndarray, "cams frames"]:
    """``[C, T]`` frames in which a detector misses a person altogether, in runs of ``run_frames``
    (uniform, inclusive) whose starts are drawn so that a share ``rate`` of frames is covered."""
    C, T = shape
    lo, hi = run_frames
    lengths = np.arange(lo, hi + 1)
    q = _start_rate(rate, lengths)
    start = rng.random((C, T)) < q
    length = rng.integers(lo, hi + 1, size=(C, T))
    miss = np.zeros((C, T), dtype=bool)
    for k in range(hi):
        covers = start[:, : T - k] & (length[:, : T - k] > k)
        miss[:, k:] |= covers
    return miss


def _start_rate(rate: float, lengths: np.ndarray) -> float:
    """The per-frame start probability whose runs (lengths uniform over ``lengths``) cover ``rate``
    of the frames: ``1 − Π_k (1 − q·P(L > k)) = rate``, solved by bisection."""
    if rate <= 0:
        return 0.0
    longer = np.array([np.mean(lengths > k) for k in range(int(lengths.max()))])
    lo, hi = 0.0, 1.0
    for _ in range(60):
        q = 0.5 * (lo + hi)
        lo, hi = (q, hi) if 1.0 - np.prod(1.0 - q * longer) < rate else (lo, q)
    return 0.5 * (lo + hi)


def arrange_slots(
    rng: np.random.Generator,
    present: Bool[np.ndarray, "cams frames people"],
) -> Int[np.ndarray, "cams frames people"]:
    """``[C, T, P]`` int8 whose person each slot holds (the index into ``present``'s last axis, −1 for
    an empty slot): the people present first, in an order drawn per camera and frame."""
    key = rng.random(present.shape) + 2.0 * ~present
    order = np.argsort(key, axis=-1)
    filled = np.take_along_axis(present, order, axis=-1)
    return np.where(filled, order, -1).astype(np.int8)


def fill_slots(
    identity: Int[np.ndarray, "cams frames people"],
    people: list[Float[np.ndarray, "cams frames k d"]],
    empty_conf: bool = True,
) -> Float[np.ndarray, "cams frames people k d"]:
    """``[C, T, P, K, D]`` float32 each slot's person (``people[identity]``) — NaN in an empty slot,
    with confidence (the last channel) 0 if ``empty_conf``."""
    C, T, P = identity.shape
    out = np.full((C, T, P) + np.shape(people[0])[2:], np.nan, dtype=np.float32)
    if empty_conf:
        out[..., -1] = 0.0
    for slot in range(P):
        view = out[:, :, slot]
        for who, person in enumerate(people):
            rows = identity[:, :, slot] == who  # [C, T]: whole rows copied, not a per-element mask
            view[rows] = np.asarray(person)[rows]
    return out
