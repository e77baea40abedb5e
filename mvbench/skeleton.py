"""A procedural infant skeleton: kinematic tree, proportions and the Goliath-308 keypoints on it.

This is the body that the synthetic cohort moves and that the distillation's procedural rig is
built on (``distill`` imports it), so ground truth and the trainable body share one definition.

Body frame at rest (all joint frames aligned with it): x = the body's left, y = cranial (up),
z = anterior. Lengths in mm. A joint's world transform is
``G_j = G_parent ∘ Translate(scale_j · offset_j) ∘ Rotate(R_local_j)``; skeletal scale multiplies
bone offsets (so it lengthens bones without rotating anything), pose rotates.

Each keypoint is a point rigidly attached to one joint: ``p = G_j.R @ (s · offset) + G_j.t``; face
points sit on the head ellipsoid and move with an optional linear expression basis.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from jaxtyping import Float, Int

from mvbench.layouts import FACE_REGIONS, LAYOUTS
from mvbench.rotations import rotvec_to_matrix

# ---- kinematic tree ---------------------------------------------------------------------------
# (name, parent, infant rest offset from parent (mm), dof, hinge axis, scale group)
_L, _R = 1.0, -1.0

SCALE_GROUPS = [
    "torso",
    "neck",
    "head",
    "shoulder_width",
    "upper_arm",
    "forearm",
    "hand",
    "hip_width",
    "thigh",
    "shin",
    "foot",
]
_G = {g: i for i, g in enumerate(SCALE_GROUPS)}


def _tree():
    j = [
        ("pelvis", -1, (0, 0, 0), "root", None, "torso"),
        ("spine", 0, (0, 60, -5), "ball", None, "torso"),
        ("chest", 1, (0, 70, 0), "ball", None, "torso"),
        ("neck", 2, (0, 55, 0), "ball", None, "neck"),
        ("head", 3, (0, 65, 5), "ball", None, "neck"),
    ]
    for side, s in (("left", _L), ("right", _R)):
        c = len(j)
        j += [
            (f"{side}_clavicle", 2, (s * 15, 40, 0), "ball", None, "shoulder_width"),
            (f"{side}_shoulder", c, (s * 45, 0, -5), "ball", None, "shoulder_width"),
            (f"{side}_elbow", c + 1, (0, -85, 0), "hinge", (-1, 0, 0), "upper_arm"),
            (f"{side}_wrist", c + 2, (0, -75, 0), "ball", None, "forearm"),
        ]
    for side, s in (("left", _L), ("right", _R)):
        c = len(j)
        j += [
            (f"{side}_hip", 0, (s * 35, -25, 0), "ball", None, "hip_width"),
            (f"{side}_knee", c, (0, -105, 0), "hinge", (1, 0, 0), "thigh"),
            (f"{side}_ankle", c + 1, (0, -95, 0), "ball", None, "shin"),
        ]
    # Hands hang palm-medial: fingers along -y, spread along z (thumb forward); flexion curls
    # toward the palm (medial, -x for the left hand) about ∓z.
    finger_base = {
        "thumb": (0, -14, 14),
        "forefinger": (0, -32, 9),
        "middle_finger": (0, -33, 3),
        "ring_finger": (0, -31, -3),
        "pinky_finger": (0, -28, -9),
    }
    phalanx = {
        "thumb": (11, 9),
        "forefinger": (13, 8),
        "middle_finger": (14, 9),
        "ring_finger": (13, 8),
        "pinky_finger": (10, 7),
    }
    for side, s in (("left", _L), ("right", _R)):
        wrist = [n for n, *_ in j].index(f"{side}_wrist")
        for finger, base in finger_base.items():
            c = len(j)
            p1, p2 = phalanx[finger]
            axis = (0, 0, -s)
            j += [
                (f"{side}_{finger}_mcp", wrist, base, "hinge", axis, "hand"),
                (f"{side}_{finger}_pip", c, (0, -p1, 0), "hinge", axis, "hand"),
                (f"{side}_{finger}_dip", c + 1, (0, -p2, 0), "hinge", axis, "hand"),
            ]
    return j


_TREE = _tree()
JOINT_NAMES: list[str] = [t[0] for t in _TREE]
PARENTS = np.array([t[1] for t in _TREE], dtype=np.int64)
INFANT_OFFSETS = np.array([t[2] for t in _TREE], dtype=np.float64)
DOF = [t[3] for t in _TREE]
HINGE_AXES = np.array([t[4] if t[4] is not None else (0, 0, 0) for t in _TREE], dtype=np.float64)
JOINT_SCALE_GROUP = np.array([_G[t[5]] for t in _TREE], dtype=np.int64)
N_JOINTS = len(_TREE)
BALL_JOINTS = np.array([i for i, d in enumerate(DOF) if d == "ball"], dtype=np.int64)
HINGE_JOINTS = np.array([i for i, d in enumerate(DOF) if d == "hinge"], dtype=np.int64)
FINGER_JOINTS = np.array([i for i, n in enumerate(JOINT_NAMES) if n.endswith(("_mcp", "_pip", "_dip"))])
BODY_HINGES = np.array([i for i in HINGE_JOINTS if i not in set(FINGER_JOINTS.tolist())], dtype=np.int64)
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}

# Adult proportions relative to the infant template (per scale group); an adult is ~3× an
# infant's length overall but with a relatively small head and long legs.
ADULT_RATIO = np.array([2.5, 1.6, 1.7, 3.3, 3.4, 3.3, 2.9, 2.9, 4.2, 4.4, 3.1])
ADULT_LOG_SCALE = np.log(ADULT_RATIO)

# ---- keypoints ------------------------------------------------------------------------------


def _ellipsoid_z(x, y, a=55.0, b=65.0, c=60.0):
    return c * np.sqrt(np.clip(1 - (x / a) ** 2 - (y / b) ** 2, 0.02, None))


def _face_points() -> np.ndarray:
    """``[238, 3]`` face landmarks in the head frame (infant head, mm), region by region."""
    pts: dict[str, np.ndarray] = {}
    t = lambda n: np.linspace(0, 1, n)  # noqa: E731
    y = np.linspace(48, -52, 8)
    pts["midline"] = np.stack([np.zeros(8), y, _ellipsoid_z(0, y)], -1)
    for side, s in (("left", 1), ("right", -1)):
        ex, ey = s * 19.0, 6.0
        x = s * (7 + 28 * t(9))
        yb = 20 + 4 * np.sin(np.pi * t(9))
        pts[f"{side}_eyebrow"] = np.stack([x, yb, _ellipsoid_z(x, yb) + 1], -1)
        ang = np.pi * t(24)
        x, yy = ex + s * 10 * np.cos(ang), ey + 4 * np.sin(ang)
        pts[f"{side}_upper_eye"] = np.stack([x, yy, _ellipsoid_z(x, yy)], -1)
        ang = np.pi + np.pi * t(17)
        x, yy = ex - s * 10 * np.cos(ang), ey + 3 * np.sin(ang)
        pts[f"{side}_lower_eye"] = np.stack([x, yy, _ellipsoid_z(x, yy)], -1)
        for region, r in (("iris", 4.0), ("pupil", 1.6)):
            ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
            x = np.concatenate([[ex], ex + r * np.cos(ang)])
            yy = np.concatenate([[ey], ey + r * np.sin(ang)])
            pts[f"{side}_{region}"] = np.stack([x, yy, _ellipsoid_z(x, yy) + 0.5], -1)
        ang = np.linspace(0, 2 * np.pi, 26, endpoint=False)
        ez, eyy = -5 + 14 * np.cos(ang), 2 + 20 * np.sin(ang)
        pts[f"{side}_ear"] = np.stack([np.full(26, s * 57.0), eyy, ez], -1)
    yn = np.concatenate([np.linspace(0, -18, 5), np.full(5, -20.0)])
    xn = np.concatenate([np.zeros(5), np.linspace(-10, 10, 5)])
    pts["nose"] = np.stack(
        [xn, yn, _ellipsoid_z(xn, yn) + np.concatenate([np.linspace(2, 9, 5), np.full(5, 4.0)])], -1
    )
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    xl = np.concatenate([16 * np.cos(ang), 11 * np.cos(ang)])
    yl = np.concatenate([-34 + 6 * np.sin(ang), -34 + 2.5 * np.sin(ang)])
    pts["lips"] = np.stack([xl, yl, _ellipsoid_z(xl, yl)], -1)
    out = np.concatenate([pts[name] for name, _, _ in FACE_REGIONS])
    assert out.shape == (238, 3)
    return out


@functools.lru_cache(maxsize=None)
def keypoint_definition() -> tuple[
    Int[np.ndarray, " 308"], Float[np.ndarray, "308 3"], Int[np.ndarray, " 308"]
]:
    """The Goliath-308 keypoints on the skeleton.

    Returns:
        joint ``[308]`` int (the joint each keypoint is attached to), offset ``[308, 3]`` mm in that
        joint's frame (infant template), scale group ``[308]`` int (which scale multiplies the offset).
    """
    lay = LAYOUTS["goliath308"]
    joint = np.zeros(308, dtype=np.int64)
    offset = np.zeros((308, 3))
    group = np.zeros(308, dtype=np.int64)
    J = JOINT_INDEX

    def put(name, jname, off, g):
        i = lay.index[name]
        joint[i], offset[i], group[i] = J[jname], off, _G[g]

    put("nose", "head", (0, -5, 58), "head")
    put("neck", "neck", (0, 0, 0), "neck")
    for side, s in (("left", 1), ("right", -1)):
        put(f"{side}_eye", "head", (s * 19, 6, 50), "head")
        put(f"{side}_ear", "head", (s * 57, 0, -5), "head")
        for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            put(f"{side}_{part}", f"{side}_{part}", (0, 0, 0), "torso")
        put(f"{side}_big_toe", f"{side}_ankle", (-s * 10, -25, 55), "foot")
        put(f"{side}_small_toe", f"{side}_ankle", (s * 18, -25, 45), "foot")
        put(f"{side}_heel", f"{side}_ankle", (0, -30, -15), "foot")
        put(f"{side}_olecranon", f"{side}_elbow", (0, 0, -12), "upper_arm")
        put(f"{side}_cubital_fossa", f"{side}_elbow", (0, 0, 10), "upper_arm")
        put(f"{side}_acromion", f"{side}_clavicle", (s * 50, 12, -5), "shoulder_width")
        tips = {"thumb": 7, "forefinger": 7, "middle_finger": 8, "ring_finger": 7, "pinky_finger": 6}
        for finger, tip in tips.items():
            put(f"{side}_{finger}_third_joint", f"{side}_{finger}_mcp", (0, 0, 0), "hand")
            put(f"{side}_{finger}2", f"{side}_{finger}_pip", (0, 0, 0), "hand")
            put(f"{side}_{finger}3", f"{side}_{finger}_dip", (0, 0, 0), "hand")
            put(f"{side}_{finger}4", f"{side}_{finger}_dip", (0, -tip, 0), "hand")
    face = _face_points()
    joint[70:] = J["head"]
    offset[70:] = face
    group[70:] = _G["head"]
    return joint, offset, group


N_EXPRESSION = 6


@functools.lru_cache(maxsize=None)
def expression_basis() -> Float[np.ndarray, "6 238 3"]:
    """``[N_EXPRESSION, 238, 3]`` mm per unit coefficient: jaw open, smile, brow raise, eye close,
    pout, cheek puff — smooth displacement fields over the face points."""
    face = _face_points()
    x, y = face[:, 0], face[:, 1]
    basis = np.zeros((N_EXPRESSION, 238, 3))
    basis[0, :, 1] = -8 * np.clip((-y - 25) / 15, 0, 1)  # jaw open
    basis[1, :, 0] = 4 * np.sign(x) * np.exp(-(((y + 34) / 6) ** 2))  # smile widens the mouth
    basis[2, :, 1] = 4 * np.exp(-(((y - 21) / 5) ** 2))  # brow raise
    basis[3, :, 1] = -2 * np.exp(-(((y - 8) / 2.5) ** 2))  # eye close
    basis[4, :, 2] = 4 * np.exp(-(((y + 34) / 6) ** 2) - (x / 14) ** 2)  # pout
    basis[5, :, 0] = 3 * np.sign(x) * np.exp(-(((y + 15) / 10) ** 2)) * (np.abs(x) > 20)  # cheeks
    return basis


# ---- forward kinematics -----------------------------------------------------------------------


def bone_offsets(
    log_scale: Float[np.ndarray, "*batch 11"] | None = None,
    template: Float[np.ndarray, "joints 3"] | None = None,
) -> Float[np.ndarray, "*batch joints 3"]:
    """``[..., J, 3]`` rest offsets scaled by ``exp(log_scale)`` per group (``log_scale [..., 11]``)."""
    tpl = INFANT_OFFSETS if template is None else template
    if log_scale is None:
        return tpl.copy()
    s = np.exp(np.asarray(log_scale, dtype=np.float64))[..., JOINT_SCALE_GROUP]
    return tpl * s[..., None]


def forward_kinematics(
    local_R: Float[np.ndarray, "*batch joints 3 3"],
    root_R: Float[np.ndarray, "*batch 3 3"],
    root_t: Float[np.ndarray, "*batch 3"],
    offsets: Float[np.ndarray, "*#batch joints 3"],
) -> tuple[Float[np.ndarray, "*batch joints 3"], Float[np.ndarray, "*batch joints 3 3"]]:
    """Joint world transforms.

    Args:
        local_R: ``[..., J, 3, 3]`` local joint rotations (row 0, the root, is ignored).
        root_R: ``[..., 3, 3]`` body → world rotation; root_t: ``[..., 3]`` pelvis position, mm.
        offsets: ``[..., J, 3]`` or ``[J, 3]`` scaled rest offsets.

    Returns:
        positions ``[..., J, 3]`` mm and world rotations ``[..., J, 3, 3]``.
    """
    local_R = np.asarray(local_R, dtype=np.float64)
    lead = local_R.shape[:-3]
    offsets = np.broadcast_to(offsets, lead + (N_JOINTS, 3))
    pos = np.zeros(lead + (N_JOINTS, 3))
    rot = np.zeros(lead + (N_JOINTS, 3, 3))
    rot[..., 0, :, :] = root_R
    pos[..., 0, :] = root_t
    for j in range(1, N_JOINTS):
        p = PARENTS[j]
        pos[..., j, :] = np.einsum("...ij,...j->...i", rot[..., p, :, :], offsets[..., j, :]) + pos[..., p, :]
        rot[..., j, :, :] = rot[..., p, :, :] @ local_R[..., j, :, :]
    return pos, rot


def keypoints_world(
    pos: Float[np.ndarray, "*batch joints 3"],
    rot: Float[np.ndarray, "*batch joints 3 3"],
    log_scale: Float[np.ndarray, "*#batch 11"] | None = None,
    expression: Float[np.ndarray, "*#batch 6"] | None = None,
) -> Float[np.ndarray, "*batch 308 3"]:
    """``[..., 308, 3]`` keypoints from FK output (``pos``, ``rot``), scaled offsets and expression."""
    joint, offset, group = keypoint_definition()
    off = np.broadcast_to(offset, pos.shape[:-2] + (308, 3)).copy()
    if expression is not None:
        off[..., 70:, :] += np.einsum(
            "...e,evd->...vd", np.asarray(expression, dtype=np.float64), expression_basis()
        )
    if log_scale is not None:
        off = off * np.exp(np.asarray(log_scale, dtype=np.float64))[..., group][..., None]
    return np.einsum("...kij,...kj->...ki", rot[..., joint, :, :], off) + pos[..., joint, :]


@dataclasses.dataclass
class BodyPose:
    """Per-frame body parameters of the synthetic skeleton (numpy, ``T`` frames).

    Attributes:
        root_R ``[T, 3, 3]`` body → world; root_t ``[T, 3]`` mm; joint_rotvec ``[T, J, 3]`` local
        axis-angle (hinge joints along their axis); log_scale ``[11]``; expression ``[T, 6]``.
    """

    root_R: Float[np.ndarray, "frames 3 3"]
    root_t: Float[np.ndarray, "frames 3"]
    joint_rotvec: Float[np.ndarray, "frames joints 3"]
    log_scale: Float[np.ndarray, " 11"]
    expression: Float[np.ndarray, "frames 6"]

    def keypoints(self) -> Float[np.ndarray, "frames 308 3"]:
        """``[T, 308, 3]`` world keypoints, mm."""
        pos, rot = self.joints()
        return keypoints_world(pos, rot, self.log_scale, self.expression)

    def joints(self) -> tuple[Float[np.ndarray, "frames joints 3"], Float[np.ndarray, "frames joints 3 3"]]:
        """Joint positions ``[T, J, 3]`` mm and world rotations ``[T, J, 3, 3]`` (forward kinematics)."""
        local = rotvec_to_matrix(self.joint_rotvec)
        return forward_kinematics(local, self.root_R, self.root_t, bone_offsets(self.log_scale))
