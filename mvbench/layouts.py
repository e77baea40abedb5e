"""Keypoint layouts (DESIGN §5): Goliath-308, MHR-70 (its first 70) and COCO-17.

A :class:`Layout` has keypoint names, a left/right flip permutation and named groups. Named joint
sets (``core11``, ``core13``, ``mhr70``, ``major12``, ``head5``, ``face238``) are defined by keypoint
*name*, so they resolve in any layout that has the joints; mapping between layouts is by name.

Face landmark names: Goliath's 238 dense face points are named here by region and index
(``face_left_eyebrow_3``); the regions and their index ranges are Goliath's.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

_BODY21 = [
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel",
]
_FINGERS = ["thumb", "forefinger", "middle_finger", "ring_finger", "pinky_finger"]
_FINGER_PARTS = ["4", "3", "2", "_third_joint"]  # tip first, as Goliath orders them


def _hand(side: str) -> list[str]:
    return [f"{side}_{finger}{part}" for finger in _FINGERS for part in _FINGER_PARTS]


_MHR70 = (
    _BODY21
    + _hand("right")
    + ["right_wrist"]
    + _hand("left")
    + ["left_wrist", "left_olecranon", "right_olecranon", "left_cubital_fossa", "right_cubital_fossa",
       "left_acromion", "right_acromion", "neck"]
)

# (region name, first index, count) for Goliath's face points 70–307.
FACE_REGIONS = [
    ("midline", 70, 8),
    ("right_eyebrow", 78, 9),
    ("left_eyebrow", 87, 9),
    ("left_upper_eye", 96, 24),
    ("right_upper_eye", 120, 24),
    ("left_lower_eye", 144, 17),
    ("right_lower_eye", 161, 17),
    ("nose", 178, 10),
    ("lips", 188, 32),
    ("left_ear", 220, 26),
    ("right_ear", 246, 26),
    ("left_iris", 272, 9),
    ("right_iris", 281, 9),
    ("left_pupil", 290, 9),
    ("right_pupil", 299, 9),
]

_FACE238 = [f"face_{region}_{i}" for region, _, n in FACE_REGIONS for i in range(n)]
_GOLIATH308 = _MHR70 + _FACE238

_COCO17 = [
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
]

# Named sets, by keypoint name (DESIGN §5).
JOINT_SETS: dict[str, list[str]] = {
    "core11": ["neck", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
               "left_wrist", "right_wrist", "left_knee", "right_knee", "left_ankle", "right_ankle"],
    "major12": ["left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"],
    "head5": ["nose", "left_eye", "right_eye", "left_ear", "right_ear"],
    "mhr70": list(_MHR70),
    "face238": list(_FACE238),
}
JOINT_SETS["core13"] = JOINT_SETS["core11"] + ["left_hip", "right_hip"]
JOINT_SETS["body"] = list(_MHR70)
JOINT_SETS["face"] = list(_FACE238)
JOINT_SETS["nonfacial"] = list(_MHR70)
JOINT_SETS["fingers"] = _hand("right") + _hand("left")


def _swap_side(name: str) -> str:
    for a, b in (("left", "right"), ("right", "left")):
        if a in name:
            return name.replace(a, b)
    return name


@dataclasses.dataclass(frozen=True)
class Layout:
    """A keypoint layout.

    Attributes:
        name: layout id (``goliath308``, ``mhr70``, ``coco17``).
        keypoints: keypoint names in index order.
    """

    name: str
    keypoints: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.keypoints)

    @functools.cached_property
    def index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.keypoints)}

    @functools.cached_property
    def flip_permutation(self) -> np.ndarray:
        """``perm`` such that ``kpts[..., perm, :]`` is the left/right mirror's keypoints."""
        return np.array([self.index.get(_swap_side(n), i) for i, n in enumerate(self.keypoints)], dtype=np.int64)

    def indices(self, names, strict: bool = True) -> np.ndarray:
        """Indices of ``names``; with ``strict=False`` names the layout lacks are skipped."""
        if strict:
            missing = [n for n in names if n not in self.index]
            if missing:
                raise KeyError(f"layout {self.name} has no keypoints {missing[:5]}{'…' if len(missing) > 5 else ''}")
        return np.array([self.index[n] for n in names if n in self.index], dtype=np.int64)

    def group(self, name: str) -> np.ndarray:
        """Indices of a named group or joint set present in this layout (``all`` = every keypoint)."""
        if name == "all":
            return np.arange(len(self), dtype=np.int64)
        return joint_set(name, self)


LAYOUTS: dict[str, Layout] = {
    "goliath308": Layout("goliath308", tuple(_GOLIATH308)),
    "mhr70": Layout("mhr70", tuple(_MHR70)),
    "coco17": Layout("coco17", tuple(_COCO17)),
}


def get_layout(layout: str | Layout) -> Layout:
    """Resolve a layout by name (or pass a :class:`Layout` through)."""
    if isinstance(layout, Layout):
        return layout
    try:
        return LAYOUTS[layout]
    except KeyError:
        raise KeyError(f"unknown keypoint layout {layout!r}; known: {sorted(LAYOUTS)}") from None


def joint_set(set_name: str, layout: str | Layout = "goliath308", strict: bool = False) -> np.ndarray:
    """Indices in ``layout`` of the named joint set (names the layout lacks are dropped unless strict).

    >>> joint_set("core11", "goliath308").tolist()
    [69, 5, 6, 7, 8, 62, 41, 11, 12, 13, 14]
    """
    lay = get_layout(layout)
    try:
        names = JOINT_SETS[set_name]
    except KeyError:
        raise KeyError(f"unknown joint set {set_name!r}; known: {sorted(JOINT_SETS)}") from None
    return lay.indices(names, strict=strict)


def mapping(src: str | Layout, dst: str | Layout) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints the two layouts share, by name: ``(src_idx, dst_idx)`` with
    ``dst_kpts[..., dst_idx, :] = src_kpts[..., src_idx, :]``."""
    s, d = get_layout(src), get_layout(dst)
    shared = [n for n in d.keypoints if n in s.index]
    return s.indices(shared), d.indices(shared)


def convert(keypoints: np.ndarray, src: str | Layout, dst: str | Layout, fill=np.nan) -> np.ndarray:
    """Re-index ``[..., J_src, D]`` keypoints into ``dst``'s layout; keypoints ``src`` lacks are ``fill``
    (NaN by default, so they count as missing, never as zero)."""
    s_idx, d_idx = mapping(src, dst)
    kp = np.asarray(keypoints)
    out = np.full(kp.shape[:-2] + (len(get_layout(dst)), kp.shape[-1]), fill, dtype=np.result_type(kp, np.float32))
    out[..., d_idx, :] = kp[..., s_idx, :]
    return out
