"""The caregiver of the synthetic cohort: an adult kneeling beside the mat who reaches over the infant.

The same skeleton as the infant (:mod:`mvbench.skeleton`) with adult proportions
(``ADULT_LOG_SCALE`` plus a per-caregiver size factor), in the world of :mod:`mvbench.synth.motion`
(z up, mat plane z = 0, the infant near the origin).

Placement: the caregiver sits on its heels, knees on the floor, facing the infant from one side —
beside it in 3 of 4 recordings, else at its feet — with its knees 4–11 cm from the infant's body.

Schedule, in fractions of the recording (so a short test recording holds every phase), each step a
raised-cosine ramp of 1.5 s (at most 12 % of the recording):

- **away** ``∈ [0, 1]``: 0 beside the mat, 1 shifted 0.8–1.1 m back (out of the rig's view; less in a
  recording so short that its ramps would make that faster than 1.2 m/s). In 3 of
  10 recordings the caregiver starts away and comes in after 8–25 % of the recording; every
  recording has a stretch (12–22 %) in which it leans out 30–70 % of the way, out of some cameras'
  images; in 3 of 10 it leaves again after 85–90 %.
- **reach** ``∈ [0, 1]`` per arm: one or two bouts in which an arm reaches to a point on the infant
  (chest, belly, a knee, a hand or the head) and rests there, the hand following the infant's body.
  The first bout falls in the longest stretch beside the mat. The torso leans over as far as the
  arm needs (solved in closed form on a circle about the pelvis), then the arm is posed by two-bone
  inverse kinematics; the lean and the arm blend from the rest pose with the reach weight.

Every other degree of freedom is a rest value plus a small band-limited signal
(:func:`mvbench.synth.motion.smooth_signals`), so the trajectories are smooth.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from mvbench.layouts import LAYOUTS
from mvbench.rotations import matrix_to_rotvec, rotvec_to_matrix
from mvbench.skeleton import (
    ADULT_LOG_SCALE,
    HINGE_AXES,
    JOINT_INDEX,
    JOINT_NAMES,
    N_EXPRESSION,
    N_JOINTS,
    PARENTS,
    BodyPose,
    bone_offsets,
    keypoints_world,
)
from mvbench.synth.motion import _GRASP, smooth_signals

_G = LAYOUTS["goliath308"].index
_J = JOINT_INDEX
_KNEE_RADIUS_MM = 50.0
_MAX_LEAN = 1.15  # rad: the torso's forward lean at most (~66°)
_MAX_SPEED_MM_S = 1200.0  # the fastest the caregiver shifts its body
# where a hand may touch the infant: (goliath308 keypoints averaged, weights, mm along the infant's
# anterior axis, probability)
_TARGETS = [
    (("left_shoulder", "right_shoulder", "neck"), (1, 1, 1), 35.0, 0.25),
    (("left_shoulder", "right_shoulder", "left_hip", "right_hip"), (0.35, 0.35, 0.65, 0.65), 45.0, 0.30),
    (("left_knee",), (1,), 20.0, 0.10),
    (("right_knee",), (1,), 20.0, 0.10),
    (("left_wrist",), (1,), 15.0, 0.10),
    (("right_wrist",), (1,), 15.0, 0.10),
    (("left_ear", "right_ear"), (1, 1), 55.0, 0.05),
]


def _ancestors(names) -> np.ndarray:
    out = set()
    for n in names:
        j = _J[n]
        while j > 0:
            out.add(j)
            j = int(PARENTS[j])
    return np.array(sorted(out), dtype=np.int64)


_BODY = np.array([i for i, n in enumerate(JOINT_NAMES) if i > 0 and not n.endswith(("_mcp", "_pip", "_dip"))])
_IK_CHAIN = _ancestors(["left_shoulder", "right_shoulder"])  # what the arms' IK needs


def _chain_kinematics(rotvec, root_R, root_t, offsets, joints):
    """Forward kinematics of ``joints`` only (sorted, each after its parent; the others left 0):
    positions ``[T, J, 3]`` and world rotations ``[T, J, 3, 3]`` as
    :func:`mvbench.skeleton.forward_kinematics` gives them."""
    T = root_R.shape[0]
    pos, rot = np.zeros((T, N_JOINTS, 3)), np.zeros((T, N_JOINTS, 3, 3))
    pos[:, 0], rot[:, 0] = root_t, root_R
    local = rotvec_to_matrix(rotvec[:, joints])
    for i, j in enumerate(joints):
        p = PARENTS[j]
        pos[:, j] = np.einsum("tij,j->ti", rot[:, p], offsets[j]) + pos[:, p]
        rot[:, j] = rot[:, p] @ local[:, i]
    return pos, rot


def sample_caregiver_log_scale(rng: np.random.Generator) -> Float[np.ndarray, " 11"]:
    """``[11]`` adult proportions (``ADULT_LOG_SCALE``) times a size factor ``exp(N(0, 0.05))``."""
    return ADULT_LOG_SCALE + rng.normal(0, 0.05)


def _ramp(u: np.ndarray, start: float, width: float) -> np.ndarray:
    """0 before ``start``, 1 after ``start + width``, a raised cosine between (C¹)."""
    x = np.clip((u - start) / max(width, 1e-9), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """``[start, stop)`` of the longest run of True in a 1-D mask (``(0, 0)`` if none)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if starts.size == 0:
        return 0, 0
    i = int(np.argmax(stops - starts))
    return int(starts[i]), int(stops[i])


def _bout(u: np.ndarray, lo: float, hi: float, width: float, rng: np.random.Generator) -> np.ndarray:
    """A reach bout inside ``[lo, hi]`` (fractions): ramp up, touch for 35–60 % of the room, ramp down."""
    room = max(hi - lo, 0.0)
    w = min(width, 0.25 * room)
    plateau = rng.uniform(0.35, 0.6) * max(room - 2 * w, 0.0)
    start = lo + w + rng.uniform(0.0, 1.0) * max(room - 2 * w - plateau, 0.0)
    return _ramp(u, start - w, w) - _ramp(u, start + plateau, w)


def _facing_frame(theta: np.ndarray) -> np.ndarray:
    """``[T, 3, 3]`` body → world for an upright body facing azimuth ``theta`` (columns: left, up,
    forward)."""
    c, s = np.cos(theta), np.sin(theta)
    z, o = np.zeros_like(theta), np.ones_like(theta)
    return np.stack([np.stack([-s, z, c], -1), np.stack([c, z, s], -1), np.stack([z, o, z], -1)], -2)


def _rot_x(angle: np.ndarray) -> np.ndarray:
    return rotvec_to_matrix(np.stack([angle, np.zeros_like(angle), np.zeros_like(angle)], -1))


def _lean_needed(q: np.ndarray, chain: np.ndarray, reach_mm: float) -> np.ndarray:
    """``[T]`` forward lean (rad) that brings a shoulder within ``reach_mm`` of a target.

    The shoulder is modelled as rigidly attached to the pelvis: ``chain`` ``[3]`` its rest offset in
    the body frame (left, up, forward); ``q`` ``[T, 3]`` the target from the pelvis in the same
    frame. A lean λ turns the (up, forward) part by λ about the left axis; the smallest λ that puts
    the shoulder at ``reach_mm`` solves ``|q − R(λ) chain| = reach_mm`` in closed form (the best
    lean where the target is out of reach, no lean where it is near).
    """
    rho = np.hypot(chain[1], chain[2])
    beta = np.arctan2(chain[2], chain[1])
    quf = np.hypot(q[:, 1], q[:, 2])
    gamma = np.arctan2(q[:, 2], q[:, 1])
    a = (q[:, 0] - chain[0]) ** 2 + quf**2 + rho**2
    kappa = np.clip((a - reach_mm**2) / (2 * rho * np.maximum(quf, 1e-6)), -1.0, 1.0)
    return gamma - beta - np.arccos(kappa)


def _two_bone_ik(
    shoulder: np.ndarray,
    parent_R: np.ndarray,
    bend_axis_world: np.ndarray,
    target: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    hinge: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Shoulder rotvec ``[T, 3]`` (in its parent's frame) and elbow angle ``[T]`` that put the wrist at
    ``target`` ``[T, 3]`` (or as near as the arm reaches), the elbow's hinge axis as close to
    ``bend_axis_world`` ``[T, 3]`` as the reach direction allows.

    ``upper``, ``lower`` ``[3]``: the elbow's offset in the shoulder frame and the wrist's in the
    elbow frame; ``hinge`` ``[3]``: the elbow's hinge axis (perpendicular to both).
    """
    l1, l2 = np.linalg.norm(upper), np.linalg.norm(lower)
    to = target - shoulder
    d = np.clip(np.linalg.norm(to, axis=-1), abs(l1 - l2) + 1.0, 0.999 * (l1 + l2))
    bend = np.arccos(np.clip((d**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0))  # 0 = straight arm
    wrist_local = upper + np.einsum("tij,j->ti", rotvec_to_matrix(bend[:, None] * hinge), lower)  # [T, 3]
    a_l = wrist_local / np.linalg.norm(wrist_local, axis=-1, keepdims=True)
    h_l = np.broadcast_to(hinge / np.linalg.norm(hinge), a_l.shape)
    a_w = to / np.linalg.norm(to, axis=-1, keepdims=True)
    h_w = bend_axis_world - np.sum(bend_axis_world * a_w, -1, keepdims=True) * a_w
    h_w /= np.linalg.norm(h_w, axis=-1, keepdims=True)
    frame_l = np.stack([a_l, h_l, np.cross(a_l, h_l)], -1)  # columns
    frame_w = np.stack([a_w, h_w, np.cross(a_w, h_w)], -1)
    world = frame_w @ np.swapaxes(frame_l, -1, -2)
    return matrix_to_rotvec(np.swapaxes(parent_R, -1, -2) @ world), bend


def sample_caregiver_motion(
    rng: np.random.Generator,
    infant: BodyPose,
    frames: int,
    fps: float,
    log_scale: Float[np.ndarray, " 11"],
    infant_keypoints: Float[np.ndarray, "frames 308 3"] | None = None,
) -> BodyPose:
    """A recording's worth of the caregiver beside the infant (see the module docstring).

    Args:
        rng: random generator (all randomness comes from it; the number of draws does not depend
            on their values).
        infant: the infant's pose in the same recording (``T`` frames): where to kneel and what to touch.
        frames: ``T``; fps: frame rate (the ramps' duration).
        log_scale: ``[11]`` the caregiver's proportions (:func:`sample_caregiver_log_scale`).
        infant_keypoints: ``[T, 308, 3]`` the infant's world keypoints if already computed
            (``infant.keypoints()``).

    Returns:
        :class:`mvbench.skeleton.BodyPose` with ``T`` frames, world mm.
    """
    T = int(frames)
    log_scale = np.asarray(log_scale, dtype=np.float64)
    u = (np.arange(T) + 0.5) / T
    width = min(1.5 * fps / T, 0.12)
    ikw = infant.keypoints() if infant_keypoints is None else np.asarray(infant_keypoints, dtype=np.float64)
    body = ikw[:, :70]
    centre = body[..., :2].reshape(-1, 2).mean(0)
    cranial = infant.root_R[:, :2, 1].mean(0)
    psi = np.arctan2(cranial[1], cranial[0])
    anterior = infant.root_R[:, :, 2]  # [T, 3], about world up (supine)

    # where to kneel: beside the infant or at its feet, knees a few cm from its body
    side = rng.choice([-1.0, 1.0])
    beside = rng.random() < 0.75
    rel = side * np.pi / 2 + rng.uniform(-0.6, 0.6) if beside else np.pi + rng.uniform(-0.5, 0.5)
    phi = psi + rel
    out = np.array([np.cos(phi), np.sin(phi)])
    extent = float(np.max((body[::5, :, :2] - centre) @ out))
    offsets = bone_offsets(log_scale)
    hip_flex = rng.uniform(0.95, 1.35)
    knee_flex = hip_flex + np.pi / 2 + rng.uniform(-0.1, 0.1)
    thigh = np.linalg.norm(offsets[_J["left_knee"]])
    pelvis_z = _KNEE_RADIUS_MM - offsets[_J["left_hip"], 1] + thigh * np.cos(hip_flex)
    r_near = extent + rng.uniform(40.0, 110.0) + _KNEE_RADIUS_MM + thigh * np.sin(hip_flex)

    # away: coming in, leaning out for a stretch, leaving
    enter, leave = rng.random(2) < 0.3
    u_enter, u_out, out_len, out_amount, u_leave = (
        rng.uniform(0.08, 0.25),
        rng.uniform(0.4, 0.5),
        rng.uniform(0.12, 0.22),
        rng.uniform(0.3, 0.7),
        rng.uniform(0.85, 0.9),
    )
    away = out_amount * (_ramp(u, u_out, width) - _ramp(u, u_out + out_len, width))
    if enter:
        away = away + 1.0 - _ramp(u, u_enter, width)
    if leave:
        away = away + _ramp(u, u_leave, width)
    away = np.clip(away, 0.0, 1.0)
    # at most 1.2 m/s at the ramp's middle, however short the recording (and so its ramps)
    away_mm = min(rng.uniform(800.0, 1100.0), _MAX_SPEED_MM_S * width * T / fps / (np.pi / 2))
    away_dir = phi + rng.uniform(-0.4, 0.4)
    sway = smooth_signals(rng, 8, T, fps, f_lo=0.05, f_hi=0.5)  # [T, 8]
    xy = (
        centre
        + r_near * out
        + away[:, None] * away_mm * np.array([np.cos(away_dir), np.sin(away_dir)])
        + 25.0 * np.tanh(sway[:, :2])
    )
    root_t = np.concatenate([xy, (pelvis_z + 8.0 * np.tanh(sway[:, 2]))[:, None]], -1)

    # reach bouts: the first in the longest stretch beside the mat, a second (6 in 10) anywhere
    lo, hi = _longest_run(away < 0.05)
    bouts = [_bout(u, lo / T, hi / T, width, rng)]
    second = _bout(u, 0.0, 1.0, width, rng) * (1.0 - away) ** 2
    bouts.append(second if rng.random() < 0.6 else np.zeros(T))
    probs = np.array([t[3] for t in _TARGETS])
    choice = rng.choice(len(_TARGETS), size=2, p=probs / probs.sum())
    stroke = smooth_signals(rng, 6, T, fps, f_lo=0.2, f_hi=1.0)
    touch = []
    for k, c in enumerate(choice):
        names, weights, lift, _ = _TARGETS[c]
        w = np.array(weights, dtype=np.float64) / np.sum(weights)
        point = np.einsum("k,tkd->td", w, ikw[:, [_G[n] for n in names]]) + lift * anterior
        touch.append(point + 15.0 * np.tanh(stroke[:, 3 * k : 3 * k + 3]))

    # the wrist above and before the touched point, so that the fingers, continuing the forearm, rest on it
    finger = [offsets[_J[f"left_middle_finger_{p}"]] for p in ("mcp", "pip", "dip")]
    hand_mm = float(np.linalg.norm(sum(finger)))
    for k, t in enumerate(touch):
        toward = t[:, :2] - xy
        toward /= np.linalg.norm(toward, axis=-1, keepdims=True)
        touch[k] = t + hand_mm * np.concatenate([-0.45 * toward, np.full((T, 1), 0.75)], -1)
    facing0 = phi + np.pi
    left0 = np.array([-np.sin(facing0), np.cos(facing0)])
    arm_side = [("left" if np.mean((t[:, :2] - xy) @ left0) > 0 else "right") for t in touch]
    reach = {s: np.zeros(T) for s in ("left", "right")}
    num = {s: np.zeros((T, 3)) for s in ("left", "right")}
    for b, t, s in zip(bouts, touch, arm_side):
        reach[s] = reach[s] + b
        num[s] = num[s] + b[:, None] * t
    # an arm's target: its bouts' points weighted by the bouts (the infant's centre while it rests)
    rest_point = np.concatenate([np.broadcast_to(centre, (T, 2)), np.full((T, 1), 100.0)], -1)
    target = {
        s: np.where(reach[s][:, None] > 1e-9, num[s] / np.maximum(reach[s], 1e-9)[:, None], rest_point)
        for s in reach
    }
    reach = {s: np.clip(r, 0.0, 1.0) for s, r in reach.items()}
    # turn toward the reached point, a little
    yaw = 0.08 * np.tanh(sway[:, 3])
    for s in ("left", "right"):
        bearing = np.arctan2(target[s][:, 1] - xy[:, 1], target[s][:, 0] - xy[:, 0])
        yaw = yaw + 0.5 * reach[s] * np.angle(np.exp(1j * (bearing - facing0)))
    facing = facing0 + yaw

    # lean: upright-ish at rest, over the infant as far as a reaching arm needs
    chain = sum(offsets[_J[n]] for n in ("spine", "chest", "left_clavicle", "left_shoulder"))
    upper, lower = offsets[_J["left_elbow"]], offsets[_J["left_wrist"]]
    arm_mm = np.linalg.norm(upper) + np.linalg.norm(lower)
    lean_rest = 0.15 + 0.08 * np.tanh(sway[:, 4])
    lean = lean_rest.copy()
    for s, mirror in (("left", 1.0), ("right", -1.0)):
        M = _facing_frame(facing)
        q = np.einsum("tji,tj->ti", M, target[s] - root_t)  # the target in (left, up, forward)
        need = _lean_needed(q, chain * np.array([mirror, 1.0, 1.0]), 0.85 * arm_mm)
        need = np.clip(need, lean_rest, _MAX_LEAN)
        lean = np.maximum(lean, lean_rest + reach[s] * (need - lean_rest))
    root_R = _facing_frame(facing) @ _rot_x(0.4 * lean)

    small = np.zeros((T, N_JOINTS, 3))
    small[:, _BODY] = smooth_signals(rng, _BODY.size * 3, T, fps, f_lo=0.05, f_hi=0.6).reshape(T, -1, 3)
    rotvec = 0.04 * np.tanh(small)
    rotvec[:, _J["spine"], 0] += 0.3 * lean
    rotvec[:, _J["chest"], 0] += 0.3 * lean
    rotvec[:, _J["neck"], 0] += 0.2
    rotvec[:, _J["head"]] += [0.25, 0.0, 0.0] + np.array([0.1, 0.3, 0.05]) * np.tanh(small[:, _J["head"]])
    for s, mirror in (("left", 1.0), ("right", -1.0)):
        # the thighs keep their place while the pelvis tilts with the lean
        rotvec[:, _J[f"{s}_hip"]] += np.array([-hip_flex, 0.0, mirror * 0.12])
        rotvec[:, _J[f"{s}_hip"], 0] -= 0.4 * lean
        rotvec[:, _J[f"{s}_ankle"]] += np.array([1.1, 0.0, 0.0])
        rotvec[:, _J[f"{s}_shoulder"]] += np.array([-0.35, 0.0, mirror * 0.15])
    angle = np.zeros((T, N_JOINTS))
    for s in ("left", "right"):
        angle[:, _J[f"{s}_knee"]] = knee_flex
        angle[:, _J[f"{s}_elbow"]] = 1.2 + 0.15 * np.tanh(small[:, _J[f"{s}_elbow"], 0])
    relax = 0.25 + 0.1 * np.tanh(small[:, [_J["left_wrist"], _J["right_wrist"]], 1])  # [T, 2] a hand's curl
    for i, name in enumerate(JOINT_NAMES):
        if name.endswith(("_mcp", "_pip", "_dip")):
            finger, part = name.split("_", 1)[1].rpartition("_")[::2]
            full = _GRASP.get(finger, _GRASP["default"])[("mcp", "pip", "dip").index(part)]
            angle[:, i] = relax[:, 0 if name.startswith("left") else 1] * full
    hinge = np.linalg.norm(HINGE_AXES, axis=-1) > 0
    rotvec[:, hinge] = angle[:, hinge, None] * HINGE_AXES[hinge]

    # the reaching arms: two-bone IK from where the torso put the shoulders, blended in by the reach
    expression = 0.3 + 0.2 * np.tanh(smooth_signals(rng, N_EXPRESSION, T, fps, f_lo=0.1, f_hi=1.0))
    pos, rot = _chain_kinematics(rotvec, root_R, root_t, offsets, _IK_CHAIN)
    for s in ("left", "right"):
        if not reach[s].any():
            continue
        sh, el = _J[f"{s}_shoulder"], _J[f"{s}_elbow"]
        bend_axis = -rot[:, _J["chest"], :, 0]  # the body's right: where the elbow's hinge points at rest
        ik_rv, ik_bend = _two_bone_ik(
            pos[:, sh],
            rot[:, _J[f"{s}_clavicle"]],
            bend_axis,
            target[s],
            offsets[el],
            offsets[_J[f"{s}_wrist"]],
            HINGE_AXES[el],
        )
        w = reach[s][:, None]
        rotvec[:, sh] = (1 - w) * rotvec[:, sh] + w * ik_rv
        bent = (1 - reach[s]) * angle[:, el] + reach[s] * ik_bend
        rotvec[:, el] = bent[:, None] * HINGE_AXES[el]
    return BodyPose(
        root_R=root_R, root_t=root_t, joint_rotvec=rotvec, log_scale=log_scale, expression=expression
    )


def caregiver_keypoints(pose: BodyPose) -> Float[np.ndarray, "frames 308 3"]:
    """``[T, 308, 3]`` world keypoints of a caregiver pose, mm (the same as :meth:`BodyPose.keypoints`)."""
    pos, rot = pose.joints()
    return keypoints_world(pos, rot, pose.log_scale, pose.expression)


# The caregiver's body as capsules, for occluding the infant and for the videos: (goliath308
# keypoint names at each end, averaged; radius in mm for adult proportions)
CAPSULES = [
    (("left_hip", "right_hip"), ("neck",), 130.0),
    (("left_ear", "right_ear"), ("nose",), 85.0),
    *[
        cap
        for s in ("left", "right")
        for cap in (
            ((f"{s}_shoulder",), (f"{s}_elbow",), 50.0),
            ((f"{s}_elbow",), (f"{s}_wrist",), 40.0),
            ((f"{s}_wrist",), (f"{s}_middle_finger_third_joint",), 45.0),
            ((f"{s}_hip",), (f"{s}_knee",), 75.0),
            ((f"{s}_knee",), (f"{s}_ankle",), 50.0),
        )
    ],
]


def capsule_ends(
    keypoints_world: Float[np.ndarray, "frames 308 3"],
) -> tuple[
    Float[np.ndarray, "frames caps 3"], Float[np.ndarray, "frames caps 3"], Float[np.ndarray, " caps"]
]:
    """The caregiver's :data:`CAPSULES` from its keypoints: ends ``a, b [T, S, 3]`` mm, radii ``[S]`` mm."""

    def end(names):
        return keypoints_world[:, [_G[n] for n in names]].mean(axis=1)

    a = np.stack([end(c[0]) for c in CAPSULES], axis=1)
    b = np.stack([end(c[1]) for c in CAPSULES], axis=1)
    return a, b, np.array([c[2] for c in CAPSULES])
