"""What the association needs to know about a body, by keypoint name: which joints to match people
on, and which bones give a person's size."""

from __future__ import annotations

import numpy as np
from jaxtyping import Int

from mvbench.layouts import JOINT_SETS, get_layout

# joints seen well by every body model and far apart on the body: they tell two people apart
MATCH_JOINTS = tuple(JOINT_SETS["head5"]) + ("neck",) + tuple(JOINT_SETS["major12"])

# (joint a, joint b, an adult's length in mm): the bones whose lengths give a person's size. The
# adult lengths are keypoint-to-keypoint distances of a 1.7 m adult; only their ratios matter (a
# size is 1.7 m times the median ratio of a person's bones to these)
BONES = (
    ("left_shoulder", "left_elbow", 290.0),
    ("right_shoulder", "right_elbow", 290.0),
    ("left_elbow", "left_wrist", 250.0),
    ("right_elbow", "right_wrist", 250.0),
    ("left_hip", "left_knee", 420.0),
    ("right_hip", "right_knee", 420.0),
    ("left_knee", "left_ankle", 400.0),
    ("right_knee", "right_ankle", 400.0),
    ("left_shoulder", "right_shoulder", 340.0),
    ("left_hip", "right_hip", 250.0),
    ("left_shoulder", "left_hip", 500.0),
    ("right_shoulder", "right_hip", 500.0),
)
ADULT_HEIGHT_MM = 1700.0
MIN_MATCH_JOINTS = 6  # a layout with fewer of MATCH_JOINTS matches people on all its joints


def match_joints(layout: str) -> Int[np.ndarray, " a"]:
    """Indices of the layout's joints that people are matched on: :data:`MATCH_JOINTS` it has, or
    all of its joints when it has fewer than :data:`MIN_MATCH_JOINTS` of them (a user layout)."""
    lay = get_layout(layout)
    idx = [lay.index[n] for n in MATCH_JOINTS if n in lay.index]
    if len(idx) < MIN_MATCH_JOINTS:
        return np.arange(len(lay), dtype=np.int64)
    return np.array(sorted(idx), dtype=np.int64)


def bones(layout: str, joints: Int[np.ndarray, " a"]) -> tuple[Int[np.ndarray, "b 2"], np.ndarray]:
    """The :data:`BONES` whose two ends are among ``joints`` of ``layout``: ``(ends [B, 2]`` as
    positions in ``joints``, ``adult lengths [B]`` mm)."""
    lay = get_layout(layout)
    pos = {int(j): i for i, j in enumerate(joints)}
    ends, lengths = [], []
    for a, b, mm in BONES:
        ia, ib = lay.index.get(a), lay.index.get(b)
        if ia in pos and ib in pos:
            ends.append((pos[ia], pos[ib]))
            lengths.append(mm)
    return np.array(ends, dtype=np.int64).reshape(-1, 2), np.array(lengths, dtype=np.float64)


def body_size_mm(points: np.ndarray, ends: np.ndarray, adult_mm: np.ndarray) -> np.ndarray:
    """A person's size from 3D joints ``[..., A, 3]`` (mm, NaN where missing).

    With bones (:func:`bones`): 1.7 m times the median ratio of the bones present to an adult's, a
    height-like figure (~1.7 m for an adult, ~0.5 m for an infant; NaN where no bone has both
    ends). A layout without any of the bones: twice the RMS distance of the joints from their
    centroid (NaN with fewer than 3 joints).
    """
    pts = np.asarray(points, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        if len(ends):
            length = np.linalg.norm(pts[..., ends[:, 0], :] - pts[..., ends[:, 1], :], axis=-1)  # [..., B]
            ratio = length / adult_mm
            n = np.isfinite(ratio).sum(-1)
            ratio = np.sort(np.where(np.isfinite(ratio), ratio, np.inf), axis=-1)  # the finite ones first
            lo = np.take_along_axis(ratio, np.maximum((n - 1) // 2, 0)[..., None], -1)[..., 0]
            hi = np.take_along_axis(ratio, np.maximum(n // 2, 0)[..., None], -1)[..., 0]
            hi = np.where(n % 2 == 1, lo, hi)
            return np.where(n > 0, ADULT_HEIGHT_MM * 0.5 * (lo + hi), np.nan)
        ok = np.isfinite(pts).all(-1)
        cnt = ok.sum(-1)
        centre = np.where(ok[..., None], pts, 0.0).sum(-2) / np.maximum(cnt, 1)[..., None]
        sq = np.where(ok, ((pts - centre[..., None, :]) ** 2).sum(-1), 0.0).sum(-1)
        return np.where(cnt >= 3, 2.0 * np.sqrt(sq / np.maximum(cnt, 1)), np.nan)
