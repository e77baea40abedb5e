"""The body parameter vector: named slices, encoded and decoded (rotations: :mod:`mvbench.rotations`).

Layout (MHR-like), in order: ``global_rot`` (6D, body → camera), ``body_pose`` (6D per ball joint,
then ``(sin θ, cos θ)`` per hinge), ``shape`` (identity blendshape coefficients), ``scale``
(skeletal scale coefficients), ``hands`` (left then right hand pose coefficients),
``expression``, ``cam`` = ``(tx/tz, ty/tz, log tz)`` (body origin in the camera frame, mm).

6D convention: ``rot6d = concat(R[:, 0], R[:, 1])`` (first two columns), decoded by Gram–Schmidt.
"""

from __future__ import annotations

import dataclasses
import json
from types import ModuleType
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from mvbench.rotations import (
    angle_axis_to_matrix,
    angle_to_sincos,
    matrix_to_rot6d,
    matrix_to_rotvec,
    rot6d_to_matrix,
    rotvec_to_matrix,
    sincos_to_matrix,
)

if TYPE_CHECKING:
    from distill.body import BodyRig

_NAMES = ("global_rot", "body_pose", "shape", "scale", "hands", "expression", "cam")


@dataclasses.dataclass(frozen=True)
class ParamLayout:
    """Sizes of the parameter slices (hashable: a static jit argument).

    Attributes:
        n_ball: 3-DoF joints (6D each); n_hinge: 1-DoF joints ((sin, cos) each); n_shape, n_scale,
        n_hand (coefficients per hand), n_expr: coefficient counts; n_body_extra: raw entries at the
        end of ``body_pose`` (SAM 3D Body's 6 joint translations; 0 for the procedural rig).
    """

    n_ball: int
    n_hinge: int
    n_shape: int
    n_scale: int
    n_hand: int
    n_expr: int
    n_body_extra: int = 0

    def sizes(self) -> dict[str, int]:
        return {
            "global_rot": 6,
            "body_pose": 6 * self.n_ball + 2 * self.n_hinge + self.n_body_extra,
            "shape": self.n_shape,
            "scale": self.n_scale,
            "hands": 2 * self.n_hand,
            "expression": self.n_expr,
            "cam": 3,
        }

    def slice(self, name: str) -> slice:
        start = 0
        for n, k in self.sizes().items():
            if n == name:
                return slice(start, start + k)
            start += k
        raise KeyError(f"no parameter slice {name!r}; have {_NAMES}")

    @property
    def size(self) -> int:
        return sum(self.sizes().values())

    def to_json(self) -> str:
        return json.dumps(
            dataclasses.asdict(self)
            | {"slices": {n: [self.slice(n).start, self.slice(n).stop] for n in _NAMES}}
        )

    @classmethod
    def from_json(cls, s: str) -> "ParamLayout":
        d = json.loads(s)
        return cls(**{f.name: int(d.get(f.name, f.default)) for f in dataclasses.fields(cls)})


def split(
    layout: ParamLayout, params: Float[np.ndarray | Array, "*batch P"]
) -> dict[str, Float[np.ndarray | Array, "*batch _"]]:
    """``params [..., P]`` → dict of the named slices ``[..., n]``."""
    return {n: params[..., layout.slice(n)] for n in _NAMES}


# ---- encode / decode (numpy, for synthetic truth) -------------------------------------------


def encode(
    rig: BodyRig,
    root_R: Float[np.ndarray, "*batch 3 3"],
    root_t: Float[np.ndarray, "*batch 3"],
    joint_rotvec: Float[np.ndarray, "*batch J 3"],
    log_scale: Float[np.ndarray, "*#batch G"],
    expression: Float[np.ndarray, "*batch E"] | None = None,
    shape: Float[np.ndarray, "*batch S"] | None = None,
) -> Float[np.ndarray, "*batch P"]:
    """True body parameters → parameter vector (numpy float64).

    Args:
        rig: a :class:`distill.body.BodyRig` (its joint lists, scale and hand bases are used).
        root_R: ``[..., 3, 3]`` body → camera rotation; root_t: ``[..., 3]`` root (pelvis) position in
            the camera frame, mm (``z > 0``).
        joint_rotvec: ``[..., J, 3]`` local axis-angle per joint (hinges along their axis).
        log_scale: ``[G]`` or ``[..., G]``; fitted to ``scale_mean + c @ scale_basis`` by least squares.
        expression: ``[..., E]`` or None (zeros); shape: ``[..., S]`` or None (zeros).

    Returns:
        ``[..., P]``. Finger angles are projected onto the hand basis (least squares).
    """
    L = rig.layout
    root_R = np.asarray(root_R, dtype=np.float64)
    lead = root_R.shape[:-2]
    rv = np.asarray(joint_rotvec, dtype=np.float64)
    out = np.zeros(lead + (L.size,))
    out[..., L.slice("global_rot")] = matrix_to_rot6d(root_R, xp=np)
    ball = matrix_to_rot6d(rotvec_to_matrix(rv[..., list(rig.ball_joints), :]), xp=np)
    axes = np.asarray(rig.hinge_axes, dtype=np.float64)
    hinge_angle = np.einsum(
        "...jd,jd->...j", rv[..., list(rig.hinge_joints), :], axes[list(rig.hinge_joints)]
    )
    body = np.concatenate(
        [ball.reshape(lead + (-1,)), angle_to_sincos(hinge_angle, xp=np).reshape(lead + (-1,))], -1
    )
    out[..., L.slice("body_pose")] = body
    basis = np.asarray(rig.scale_basis, dtype=np.float64)
    resid = np.broadcast_to(np.asarray(log_scale, dtype=np.float64), lead + basis.shape[1:]) - np.asarray(
        rig.scale_mean
    )
    out[..., L.slice("scale")] = np.linalg.lstsq(basis.T, resid.reshape(-1, basis.shape[1]).T, rcond=None)[
        0
    ].T.reshape(lead + (-1,))
    hands = []
    for side in range(2):
        idx = list(rig.hand_joints[side])
        ang = np.einsum("...jd,jd->...j", rv[..., idx, :], axes[idx]) - np.asarray(rig.hand_mean[side])
        hb = np.asarray(rig.hand_basis[side], dtype=np.float64)
        hands.append(
            np.linalg.lstsq(hb.T, ang.reshape(-1, hb.shape[1]).T, rcond=None)[0].T.reshape(lead + (-1,))
        )
    out[..., L.slice("hands")] = np.concatenate(hands, -1)
    if expression is not None:
        out[..., L.slice("expression")] = expression
    if shape is not None:
        out[..., L.slice("shape")] = shape
    t = np.asarray(root_t, dtype=np.float64)
    out[..., L.slice("cam")] = np.stack([t[..., 0] / t[..., 2], t[..., 1] / t[..., 2], np.log(t[..., 2])], -1)
    return out


def decode_pose(
    rig: BodyRig, params: Float[np.ndarray | Array, " P"], xp: ModuleType = jnp
) -> tuple[Float[Array, "J 3 3"], Float[Array, "3 3"], Float[Array, "3"], Float[Array, " G"]]:
    """Parameter vector ``[P]`` → local joint rotations ``[J, 3, 3]``, root R ``[3,3]``, root t ``[3]``
    (mm, camera frame), log_scale ``[G]`` (jnp by default; used by :func:`distill.body.forward`)."""
    L = rig.layout
    p = split(L, params)
    J = len(rig.parents)
    arr = np.asarray if xp is np else (lambda a: a)
    local = xp.broadcast_to(xp.eye(3, dtype=params.dtype), (J, 3, 3))
    nb = len(rig.ball_joints)
    bp = p["body_pose"]
    axes = arr(rig.hinge_axes)
    if nb:
        Rb = rot6d_to_matrix(bp[: 6 * nb].reshape(nb, 6), xp)
        local = _set_rows(local, rig.ball_joints, Rb, xp)
    if rig.hinge_joints:
        sc = bp[6 * nb :].reshape(-1, 2)
        Rh = sincos_to_matrix(sc, axes[np.asarray(rig.hinge_joints)], xp)
        local = _set_rows(local, rig.hinge_joints, Rh, xp)
    hc = p["hands"].reshape(2, -1)
    for side in range(2):
        idx = rig.hand_joints[side]
        if idx:
            ang = arr(rig.hand_mean)[side] + hc[side] @ arr(rig.hand_basis)[side]
            local = _set_rows(local, idx, angle_axis_to_matrix(ang, axes[np.asarray(idx)], xp), xp)
    root_R = rot6d_to_matrix(p["global_rot"], xp)
    c = p["cam"]
    tz = xp.exp(c[2])
    root_t = xp.stack([c[0] * tz, c[1] * tz, tz])
    log_scale = arr(rig.scale_mean) + p["scale"] @ arr(rig.scale_basis)
    return local, root_R, root_t, log_scale


def _set_rows(a, idx, v, xp):
    idx = np.asarray(idx)
    if xp is np:
        a = np.array(a)
        a[idx] = v
        return a
    return a.at[idx].set(v.astype(a.dtype))


def decode(rig: BodyRig, params: Float[np.ndarray, "*batch P"]) -> dict[str, np.ndarray]:
    """Parameter vector ``[..., P]`` → numpy dict: root_R, root_t, joint_rotvec ``[..., J, 3]``,
    log_scale, shape, expression, finger_angles ``[..., 2, n]``."""
    params = np.asarray(params, dtype=np.float64)
    lead = params.shape[:-1]
    flat = params.reshape(-1, params.shape[-1])
    recs = [decode_pose(rig, q, xp=np) for q in flat]
    local = np.stack([r[0] for r in recs])
    p = split(rig.layout, params)
    fingers = np.stack(
        [
            np.asarray(rig.hand_mean)[s]
            + p["hands"].reshape(lead + (2, -1))[..., s, :] @ np.asarray(rig.hand_basis)[s]
            for s in range(2)
        ],
        -2,
    )
    return {
        "root_R": np.stack([r[1] for r in recs]).reshape(lead + (3, 3)),
        "root_t": np.stack([r[2] for r in recs]).reshape(lead + (3,)),
        "joint_rotvec": matrix_to_rotvec(local).reshape(lead + local.shape[1:2] + (3,)),
        "log_scale": np.stack([r[3] for r in recs]).reshape(lead + (-1,)),
        "shape": p["shape"],
        "expression": p["expression"],
        "finger_angles": fingers,
    }


def rest_params(rig: BodyRig, tz_mm: float = 1000.0) -> Float[np.ndarray, " P"]:
    """``[P]``: identity rotations, zero coefficients (mean shape/scale), body at (0, 0, tz_mm)."""
    J = len(rig.parents)
    return encode(rig, np.eye(3), np.array([0.0, 0.0, tz_mm]), np.zeros((J, 3)), np.asarray(rig.scale_mean))
