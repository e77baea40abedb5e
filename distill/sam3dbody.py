"""SAM 3D Body's pose and camera heads, and the MHR body they drive (the student of the study).

Read from SAM 3D Body's public code (``sam_3d_body/models/heads/mhr_head.py``, ``camera_head.py``,
``modules/mhr_utils.py``, ``modules/transformer.py``, ``meta_arch/sam3d_body.py``); this is an
independent implementation.

**Output layout** (:data:`LAYOUT`, 522 = SAM 3D Body's 519 pose outputs + its 3 camera outputs):

| rows | slice | content |
| --- | --- | --- |
| 0:6 | ``global_rot`` | global rotation, 6D (first two columns) |
| 6:266 | ``body_pose`` | 23 three-DoF joints × 6D, 58 one-DoF joints × (sin, cos), 6 translations |
| 266:311 | ``shape`` | identity coefficients (45) |
| 311:339 | ``scale`` | scale PCA (28): MHR scales = ``scale_mean + c @ scale_comps`` |
| 339:447 | ``hands`` | hand PCA, left then right (2 × 54): hand cont = ``hand_mean + c @ hand_comps`` |
| 447:519 | ``expression`` | face expression (72; multiplied by 0, as SAM 3D Body does at inference) |
| 519:522 | ``cam`` | head: SAM 3D Body's raw ``(s, tx, ty)``; body: ``(x/z, y/z, log z)`` mm |

**Pose → MHR model parameters** (``MHRHead.forward``/``mhr_forward``): the global 6D → rotation
matrix → intrinsic ZYX Euler angles ``(θz, θy, θx)`` placed, in that order, at model parameters
3:6 (as SAM 3D Body does; translation 0:3 is 0); body cont → 133 joint Euler angles (6D →
``XYZ``-Euler, (sin, cos) → atan2, translations as is) at SAM 3D Body's index tables, the hand
and jaw entries zeroed; the first 130 follow; the hands (PCA → 54 cont → 27 angles) are written at
``hand_joint_idxs_left/right``; the 68 scales close the 204-vector. MHR runs with identity = shape,
expression = 0, correctives on; its cm outputs have y and z flipped ("camera system difference")
and are shifted by the camera translation.

The heads that output this layout and their checkpoints: :mod:`distill.sam3dbody_head`.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from distill.body import BodyOutput
from distill.params import ParamLayout
from mvbench.errors import InputError
from mvbench.rotations import matrix_to_euler_zyx, rot6d_to_matrix, safe_atan2

if TYPE_CHECKING:
    from distill.mhr import MHRAsset

LAYOUT = ParamLayout(n_ball=23, n_hinge=58, n_shape=45, n_scale=28, n_hand=54, n_expr=72, n_body_extra=6)
N_POSE = 519

# SAM 3D Body's index tables (mhr_utils.compact_cont_to_model_params_body), into the 133 body params
BODY_3DOF = np.array(
    [
        (0, 2, 4),
        (6, 8, 10),
        (12, 13, 14),
        (15, 16, 17),
        (18, 19, 20),
        (21, 22, 23),
        (24, 25, 26),
        (27, 28, 29),
        (34, 35, 36),
        (37, 38, 39),
        (44, 45, 46),
        (53, 54, 55),
        (64, 65, 66),
        (85, 69, 73),
        (86, 70, 79),
        (87, 71, 82),
        (88, 72, 76),
        (91, 92, 93),
        (112, 96, 100),
        (113, 97, 106),
        (114, 98, 109),
        (115, 99, 103),
        (130, 131, 132),
    ]
)
BODY_1DOF = np.array(
    [
        1,
        3,
        5,
        7,
        9,
        11,
        30,
        31,
        32,
        33,
        40,
        41,
        42,
        43,
        47,
        48,
        49,
        50,
        51,
        52,
        56,
        57,
        58,
        59,
        60,
        61,
        62,
        63,
        67,
        68,
        74,
        75,
        77,
        78,
        80,
        81,
        83,
        84,
        89,
        90,
        94,
        95,
        101,
        102,
        104,
        105,
        107,
        108,
        110,
        111,
        116,
        117,
        118,
        119,
        120,
        121,
        122,
        123,
    ]
)
BODY_TRANS = np.arange(124, 130)
BODY_HAND = np.arange(62, 116)  # mhr_param_hand_idxs: zeroed (the hand PCA drives them)
HAND_DOFS = (3, 1, 1, 3, 1, 1, 3, 1, 1, 3, 1, 1, 2, 3, 1, 1)


def _hand_tables():
    c3, c1, m3, m1 = [], [], [], []
    ci = mi = 0
    for k in HAND_DOFS:
        (c3 if k == 3 else c1).extend(range(ci, ci + 2 * k))
        (m3 if k == 3 else m1).extend(range(mi, mi + k))
        ci, mi = ci + 2 * k, mi + k
    return tuple(np.array(a) for a in (c3, c1, m3, m1))


HAND_CONT_3, HAND_CONT_1, HAND_MP_3, HAND_MP_1 = _hand_tables()


def _l2n(v):
    return v / jnp.sqrt(jnp.maximum(jnp.sum(v * v, -1, keepdims=True), 1e-24))


def xyz_from_6d(c: Float[Array, "*batch 6"]) -> Float[Array, "*batch 3"]:
    """``[..., 6]`` → ``[..., 3]`` XYZ Euler angles (``mhr_utils.batchXYZfrom6D``)."""
    x = _l2n(c[..., :3])
    z = _l2n(jnp.cross(x, c[..., 3:]))
    y = jnp.cross(z, x)
    m = jnp.stack([x, y, z], -1)
    sy = jnp.sqrt(m[..., 0, 0] ** 2 + m[..., 1, 0] ** 2 + 1e-30)
    singular = sy < 1e-6
    ex = jnp.where(singular, safe_atan2(-m[..., 1, 2], m[..., 1, 1]), safe_atan2(m[..., 2, 1], m[..., 2, 2]))
    ey = safe_atan2(-m[..., 2, 0], sy)
    ez = jnp.where(singular, 0.0, safe_atan2(m[..., 1, 0], m[..., 0, 0]))
    return jnp.stack([ex, ey, ez], -1)


def body_cont_to_params(cont: Float[Array, " 260"]) -> Float[Array, " 133"]:
    """``[260]`` body cont → ``[133]`` body model parameters (hands and jaw zeroed)."""
    n3 = 6 * len(BODY_3DOF)
    e3 = xyz_from_6d(cont[:n3].reshape(-1, 6)).reshape(-1)
    sc = cont[n3 : n3 + 2 * len(BODY_1DOF)].reshape(-1, 2)
    out = jnp.zeros(133, cont.dtype)
    out = out.at[BODY_3DOF.reshape(-1)].set(e3).at[BODY_1DOF].set(safe_atan2(sc[:, 0], sc[:, 1]))
    out = out.at[BODY_TRANS].set(cont[n3 + 2 * len(BODY_1DOF) :])
    return out.at[BODY_HAND].set(0.0).at[130:].set(0.0)


def hand_cont_to_params(cont: Float[Array, " 54"]) -> Float[Array, " 27"]:
    """``[54]`` hand cont → ``[27]`` hand joint angles (``compact_cont_to_model_params_hand``)."""
    e3 = xyz_from_6d(cont[HAND_CONT_3].reshape(-1, 6)).reshape(-1)
    sc = cont[HAND_CONT_1].reshape(-1, 2)
    return jnp.zeros(27, cont.dtype).at[HAND_MP_3].set(e3).at[HAND_MP_1].set(safe_atan2(sc[:, 0], sc[:, 1]))


@dataclasses.dataclass
class Sam3dBuffers:
    """SAM 3D Body's fixed MHR-head buffers (numpy)."""

    scale_mean: np.ndarray  # [68]
    scale_comps: np.ndarray  # [28, 68]
    hand_pose_mean: np.ndarray  # [54]
    hand_pose_comps: np.ndarray  # [54, 54]
    hand_joint_idxs_left: np.ndarray  # [27] into the 136 pose model parameters
    hand_joint_idxs_right: np.ndarray  # [27]
    keypoint_mapping: np.ndarray | None = None  # [308, V + J] dense, or None


class MHRBody(eqx.Module):
    """The MHR body driven by SAM 3D Body's outputs: the body-model interface (:mod:`distill.body_model`).

    ``forward(params [522])`` → :class:`distill.body.BodyOutput` in the camera frame, **mm** (MHR's
    cm × 10, y/z flipped, shifted by the ``cam`` slice ``(x/z, y/z, log z)``); ``log_scale`` holds
    the 68 MHR scales. The 308 keypoints are the keypoint map over ``[vertices; joints]`` (MHR-70 =
    the first 70).
    """

    asset: object  # distill.mhr.MHRAsset
    scale_mean: jax.Array
    scale_comps: jax.Array
    hand_pose_mean: jax.Array
    hand_pose_comps: jax.Array
    hand_left: jax.Array
    hand_right: jax.Array
    layout: ParamLayout = eqx.field(static=True, default=LAYOUT)
    units = "mm"

    @property
    def faces(self) -> Int[Array, "F 3"]:
        return self.asset.faces

    @property
    def n_keypoints(self) -> int:
        return self.asset.n_keypoints

    @property
    def n_vertices(self) -> int:
        return self.asset.n_vertices

    def model_params(
        self, params: Float[Array, " 522"]
    ) -> tuple[Float[Array, " 45"], Float[Array, " 204"], Float[Array, " 72"]]:
        """``[522]`` → MHR ``(identity [45], model_params [204], expression [72])``."""
        L = self.layout
        R = rot6d_to_matrix(params[L.slice("global_rot")])
        body = body_cont_to_params(params[L.slice("body_pose")])
        pose = jnp.concatenate([jnp.zeros(3, params.dtype), matrix_to_euler_zyx(R), body[:130]])
        hands = params[L.slice("hands")].reshape(2, -1)
        for side, idx in ((0, self.hand_left), (1, self.hand_right)):
            hc = self.hand_pose_mean + hands[side] @ self.hand_pose_comps
            pose = pose.at[idx].set(hand_cont_to_params(hc))
        scales = self.scale_mean + params[L.slice("scale")] @ self.scale_comps
        return params[L.slice("shape")], jnp.concatenate([pose, scales]), 0.0 * params[L.slice("expression")]

    def forward(self, params: Float[Array, " 522"]) -> BodyOutput:
        from distill import mhr

        identity, theta, expr = self.model_params(params)
        out = mhr.forward(self.asset, identity, theta, expr)
        kp = mhr.keypoints(self.asset, out.vertices, out.joints)
        flip = jnp.asarray([10.0, -10.0, -10.0], params.dtype)  # cm → mm, y/z flip
        c = params[self.layout.slice("cam")]
        tz = jnp.exp(c[2])
        t = jnp.stack([c[0] * tz, c[1] * tz, tz])
        D = jnp.diag(jnp.asarray([1.0, -1.0, -1.0], params.dtype))
        return BodyOutput(
            out.vertices * flip + t,
            out.joints * flip + t,
            kp * flip + t,
            jnp.einsum("ab,jbc->jac", D, out.joint_rotations),
            theta[136:],
        )


def make_body(asset: MHRAsset, buffers: Sam3dBuffers | None, dtype: jnp.dtype = jnp.float32) -> MHRBody:
    """An :class:`MHRBody` from an :class:`distill.mhr.MHRAsset` and SAM 3D Body's buffers (the
    keypoint map comes from the asset, else from ``buffers.keypoint_mapping``)."""
    if buffers is None:
        raise InputError(
            None,
            "the MHR body needs SAM 3D Body's scale/hand PCA buffers: set "
            '[model] head = "sam3dbody:CKPT" (or convert the asset with --sam3dbody CKPT)',
        )
    if asset.kp_rows is None:
        km = buffers.keypoint_mapping
        if km is None:
            raise InputError(
                None, "no keypoint map: neither the MHR asset nor the SAM 3D Body checkpoint has one"
            )
        if km.shape[1] != asset.n_vertices + asset.n_joints:
            raise InputError(
                None,
                f"SAM 3D Body keypoint_mapping is {km.shape}, the MHR asset has "
                f"{asset.n_vertices} vertices + {asset.n_joints} joints",
            )
        r, c = np.nonzero(km)
        asset = dataclasses.replace(
            asset,
            kp_rows=jnp.asarray(r, jnp.int32),
            kp_cols=jnp.asarray(c, jnp.int32),
            kp_weights=jnp.asarray(km[r, c], dtype),
            n_keypoints=int(km.shape[0]),
        )
    f = lambda a: jnp.asarray(np.asarray(a), dtype)  # noqa: E731
    return MHRBody(
        asset,
        f(buffers.scale_mean),
        f(buffers.scale_comps),
        f(buffers.hand_pose_mean),
        f(buffers.hand_pose_comps),
        jnp.asarray(buffers.hand_joint_idxs_left, jnp.int32),
        jnp.asarray(buffers.hand_joint_idxs_right, jnp.int32),
    )


def buffers_from_npz(z: Mapping[str, np.ndarray]) -> Sam3dBuffers | None:
    """SAM 3D Body buffers stored in an MHR asset npz (keys ``s3d_<name>``), or None."""
    names = [f.name for f in dataclasses.fields(Sam3dBuffers)]
    if not all(f"s3d_{n}" in z for n in names[:-1]):
        return None
    return Sam3dBuffers(**{n: (np.asarray(z[f"s3d_{n}"]) if f"s3d_{n}" in z else None) for n in names})


def zero_pose_init() -> Float[np.ndarray, " 519"]:
    """``[519]`` SAM 3D Body's zero-pose initial estimate (``MHRHead.get_zero_pose_init``): identity
    6D rotation, every body joint at angle 0 (6D identity, (sin, cos) = (0, 1)), zeros elsewhere."""
    v = np.zeros(N_POSE, np.float32)
    v[:6] = [1, 0, 0, 0, 1, 0]
    n3 = len(BODY_3DOF)
    v[6 : 6 + 6 * n3] = np.tile([1, 0, 0, 0, 1, 0], n3)
    v[6 + 6 * n3 : 6 + 6 * n3 + 2 * len(BODY_1DOF)] = np.tile([0, 1], len(BODY_1DOF))
    return v


def load_body_spec(
    asset_path: str | os.PathLike, buffers: Sam3dBuffers | None, dtype: jnp.dtype = jnp.float32
) -> MHRBody:
    """``mhr:PATH`` → an :class:`MHRBody` (PATH = an asset npz, or a folder holding one named ``mhr*.npz``)."""
    from distill import mhr

    p = Path(asset_path)
    if p.is_dir():
        cands = sorted(p.glob("mhr*.npz"))
        if not cands:
            raise InputError(p, "no converted MHR asset (mhr*.npz) here; run `mvbench distill convert-mhr`")
        p = cands[0]
    asset = mhr.load_asset(p, dtype=dtype)
    if buffers is None:
        with np.load(p, allow_pickle=False) as z:
            buffers = buffers_from_npz(z)
    return make_body(asset, buffers, dtype)


def synthetic_buffers(seed: int = 0) -> Sam3dBuffers:
    """Random SAM 3D Body buffers of the real shapes (benchmarks and tests): scale PCA around 0,
    the hand PCA = identity around the zero hand pose, hands written at pose parameters 68–121."""
    rng = np.random.default_rng(seed)
    hand0 = np.zeros(54, np.float32)
    i = 0
    for k in HAND_DOFS:
        hand0[i : i + 2 * k] = [1, 0, 0, 0, 1, 0] if k == 3 else np.tile([0.0, 1.0], k)
        i += 2 * k
    return Sam3dBuffers(
        np.zeros(68, np.float32),
        rng.normal(0, 0.05, (28, 68)).astype(np.float32),
        hand0,
        np.eye(54, dtype=np.float32),
        np.arange(68, 95),
        np.arange(95, 122),
    )
