"""Spontaneous movement of a supine infant as smooth, band-limited joint-angle trajectories.

The infant lies on its back on a mat (world z up, mat plane z = 0): the skeleton's body frame
(x = left, y = cranial, z = anterior) is the world frame up to a per-infant heading about z and a
slow roll, so "anterior" points at the ceiling. Each degree of freedom follows
``mean + amp · tanh(s(t))`` with ``s`` a unit-variance sum of random sinusoids (0.05–0.8 Hz): smooth,
bounded by ``mean ± amp`` and different per infant and recording.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from mvbench.skeleton import (
    DOF,
    HINGE_AXES,
    JOINT_NAMES,
    N_EXPRESSION,
    N_JOINTS,
    SCALE_GROUPS,
    BodyPose,
    rotvec_to_matrix,
)


def smooth_signals(
    rng: np.random.Generator,
    n: int,
    frames: int,
    fps: float,
    f_lo: float = 0.05,
    f_hi: float = 0.8,
    n_components: int = 6,
) -> Float[np.ndarray, "frames n"]:
    """``[frames, n]`` independent smooth signals with unit variance (over random phases).

    Each is a sum of ``n_components`` sinusoids with frequencies uniform in ``[f_lo, f_hi]`` Hz and
    amplitudes falling as 1/f (slow movements dominate, as in real spontaneous movement).
    """
    t = np.arange(frames) / fps
    f = rng.uniform(f_lo, f_hi, size=(n_components, n))
    phase = rng.uniform(0, 2 * np.pi, size=(n_components, n))
    amp = 1.0 / f
    amp /= np.sqrt(0.5 * np.sum(amp**2, axis=0, keepdims=True))
    return np.einsum("kn,tkn->tn", amp, np.sin(2 * np.pi * f[None] * t[:, None, None] + phase[None]))


def _mirror(rv) -> np.ndarray:
    """Rotation vector of the left/right mirror image (x → −x): an axial vector keeps x, flips y, z."""
    rv = np.asarray(rv, dtype=np.float64)
    return rv * np.array([1.0, -1.0, -1.0])


# Ball joints: (mean rotvec, amplitude) for the left side (right side mirrored), radians.
# Shoulder/hip flexion is −x (limb toward the ceiling), abduction +z on the left.
_BALL = {
    "spine": ((0, 0, 0), (0.08, 0.08, 0.06)),
    "chest": ((0, 0, 0), (0.06, 0.06, 0.05)),
    "neck": ((-0.05, 0, 0), (0.15, 0.2, 0.1)),
    "head": ((0, 0, 0), (0.2, 0.7, 0.12)),
    "clavicle": ((0, 0, 0), (0.05, 0.05, 0.08)),
    "shoulder": ((-0.5, 0.0, 0.7), (0.7, 0.4, 0.6)),
    "wrist": ((0, 0, 0), (0.4, 0.3, 0.3)),
    "hip": ((-1.0, 0.0, 0.4), (0.55, 0.25, 0.3)),
    "ankle": ((0.0, 0, 0), (0.3, 0.2, 0.2)),
}
# Hinges: (mean, amplitude, lower limit, upper limit), radians.
_HINGE = {"elbow": (1.1, 0.9, 0.05, 2.4), "knee": (1.3, 0.8, 0.05, 2.4)}
# Finger flexion at full grasp (mcp, pip, dip), radians.
_GRASP = {"thumb": (0.7, 0.8, 0.6), "default": (1.3, 1.5, 1.0)}


def _ball_table() -> tuple[np.ndarray, np.ndarray]:
    mean = np.zeros((N_JOINTS, 3))
    amp = np.zeros((N_JOINTS, 3))
    for i, name in enumerate(JOINT_NAMES):
        if DOF[i] != "ball":
            continue
        side, _, base = name.partition("_") if name.startswith(("left_", "right_")) else ("", "", name)
        m, a = _BALL[base]
        mean[i] = _mirror(m) if side == "right" else m
        amp[i] = a
    return mean, amp


_BALL_MEAN, _BALL_AMP = _ball_table()


def sample_log_scale(
    rng: np.random.Generator, spread: float = 0.04, global_spread: float = 0.05
) -> Float[np.ndarray, " 11"]:
    """``[11]`` per-infant skeletal log-scales around the infant template (0): a common size
    factor plus a per-group proportion change."""
    return rng.normal(0, global_spread) + rng.normal(0, spread, size=len(SCALE_GROUPS))


def sample_motion(
    rng: np.random.Generator,
    frames: int,
    fps: float = 30.0,
    log_scale: Float[np.ndarray, " 11"] | None = None,
    heading: float | None = None,
) -> BodyPose:
    """A recording's worth of supine spontaneous movement.

    Args:
        rng: random generator (all randomness comes from it).
        frames: number of frames ``T``; fps: frame rate (sets the movement's time scale).
        log_scale: ``[11]`` skeletal log-scales (default: sampled with :func:`sample_log_scale`).
        heading: body heading about world z, rad (default: uniform within ±25° of head at +y).

    Returns:
        :class:`mvbench.skeleton.BodyPose` with ``T`` frames; the pelvis 60–80 mm above the mat and
        the body's middle near the world origin.
    """
    log_scale = sample_log_scale(rng) if log_scale is None else np.asarray(log_scale, dtype=np.float64)
    heading = rng.uniform(-0.45, 0.45) if heading is None else heading
    T = frames
    rotvec = np.zeros((T, N_JOINTS, 3))

    s_ball = smooth_signals(rng, N_JOINTS * 3, T, fps).reshape(T, N_JOINTS, 3)
    rotvec[:] = _BALL_MEAN + _BALL_AMP * np.tanh(s_ball)

    s_hinge = smooth_signals(rng, N_JOINTS, T, fps)
    s_finger = smooth_signals(rng, N_JOINTS, T, fps, f_lo=0.1, f_hi=1.2)
    grasp = 0.5 + 0.5 * np.tanh(1.5 * smooth_signals(rng, 2, T, fps, f_lo=0.1, f_hi=0.7))  # [T, 2]
    angle = np.zeros((T, N_JOINTS))
    for i, name in enumerate(JOINT_NAMES):
        if DOF[i] != "hinge":
            continue
        base = name.split("_", 1)[1]
        if base in _HINGE:
            m, a, lo, hi = _HINGE[base]
            angle[:, i] = np.clip(m + a * np.tanh(s_hinge[:, i]), lo, hi)
        else:  # finger joints: the hand's grasp signal plus a little per-finger play
            finger, _, part = base.rpartition("_")
            full = _GRASP.get(finger, _GRASP["default"])[("mcp", "pip", "dip").index(part)]
            g = grasp[:, 0 if name.startswith("left") else 1]
            angle[:, i] = np.clip(g * full + 0.12 * np.tanh(s_finger[:, i]), -0.1, full + 0.1)
    hinge = np.array([d == "hinge" for d in DOF])
    rotvec[:, hinge] = angle[:, hinge, None] * HINGE_AXES[hinge]
    rotvec[:, 0] = 0.0

    root_s = smooth_signals(rng, 6, T, fps, f_lo=0.03, f_hi=0.3)
    roll = 0.12 * np.tanh(root_s[:, 0])  # about the body's long axis
    pitch = 0.03 * np.tanh(root_s[:, 1])
    yaw = heading + 0.05 * np.tanh(root_s[:, 2])
    Rz = rotvec_to_matrix(np.stack([np.zeros(T), np.zeros(T), yaw], -1))
    Ry = rotvec_to_matrix(np.stack([np.zeros(T), roll, np.zeros(T)], -1))
    Rx = rotvec_to_matrix(np.stack([pitch, np.zeros(T), np.zeros(T)], -1))
    root_R = Rz @ Ry @ Rx
    height = rng.uniform(65.0, 78.0) + 3.0 * np.tanh(root_s[:, 5])
    # the pelvis sits ~60 mm caudal of the body's middle (head top to heels)
    local = np.stack(
        [
            15.0 * np.tanh(root_s[:, 3]),
            -60.0 * np.exp(log_scale[0]) + 15.0 * np.tanh(root_s[:, 4]),
            np.zeros(T),
        ],
        -1,
    )
    root_t = np.einsum("tij,tj->ti", Rz, local) + height[:, None] * np.array([0.0, 0.0, 1.0])

    expression = 0.5 + 0.5 * np.tanh(smooth_signals(rng, N_EXPRESSION, T, fps, f_lo=0.1, f_hi=1.0) - 1.0)
    return BodyPose(
        root_R=root_R, root_t=root_t, joint_rotvec=rotvec, log_scale=log_scale, expression=expression
    )
