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

**Camera** (``PerspectiveHead.perspective_projection``, ``is_atlas``): ``s ← −s``, ``ty ← −ty``;
``b = bbox_size · s``; ``tz = 2f / b``; ``t = (tx + 2(c_x − p_x)/b, ty + 2(c_y − p_y)/b, tz)`` m, with
``f`` the focal length, ``c`` the box centre and ``p`` the principal point (SAM 3D Body's default
intrinsics: ``f = √(W² + H²)``, ``p`` = image centre). Here every term is taken from the crop
camera (``f_crop / W_crop = f / bbox_size``), so the crop intrinsics the trainer already has suffice:
:meth:`SAM3DHead.resolve_camera`.

**Checkpoint → Equinox** (:func:`load_checkpoint`; a SAM 3D Body ``state_dict`` in safetensors, npz,
or a torch file with the ``torch`` extra; a top-level ``state_dict``/``model`` wrapper and a
``module.``/``model.`` prefix are removed):

| state-dict key | Equinox |
| --- | --- |
| ``head_pose.proj.layers.{i}.0.weight`` / ``.bias`` (i < depth − 1) | ``SAM3DHead.pose[i]`` (ReLU after) |
| ``head_pose.proj.layers.{depth−1}.weight`` / ``.bias`` | ``SAM3DHead.pose[-1]`` (519 outputs) |
| ``init_pose.weight`` ``[1, 519]`` | ``SAM3DHead.init_pose`` |
| ``head_camera.proj.layers…`` (same pattern, 3 outputs) | ``SAM3DHead.camera`` |
| ``init_camera.weight`` ``[1, 3]`` | ``SAM3DHead.init_camera`` |
| ``head_pose.scale_mean`` [68], ``scale_comps`` [28, 68] | :class:`Sam3dBuffers` |
| ``head_pose.hand_pose_mean`` [54], ``hand_pose_comps`` [54, 54] | :class:`Sam3dBuffers` |
| ``head_pose.hand_joint_idxs_left`` / ``_right`` [27] | :class:`Sam3dBuffers` |
| ``head_pose.keypoint_mapping`` [308, V + J] | keypoint map (sparse; used when the asset has none) |

Equinox's ``Linear.weight`` is ``[out, in]`` like torch's, so weights are copied as they are.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from distill.body import BodyOutput
from distill.params import ParamLayout
from mvbench.errors import InputError
from mvbench.rotations import matrix_to_euler_zyx, rot6d_to_matrix, safe_atan2

LAYOUT = ParamLayout(n_ball=23, n_hinge=58, n_shape=45, n_scale=28, n_hand=54, n_expr=72, n_body_extra=6)
N_POSE = 519

# SAM 3D Body's index tables (mhr_utils.compact_cont_to_model_params_body), into the 133 body params
BODY_3DOF = np.array([(0, 2, 4), (6, 8, 10), (12, 13, 14), (15, 16, 17), (18, 19, 20), (21, 22, 23), (24, 25, 26),
                      (27, 28, 29), (34, 35, 36), (37, 38, 39), (44, 45, 46), (53, 54, 55), (64, 65, 66), (85, 69, 73),
                      (86, 70, 79), (87, 71, 82), (88, 72, 76), (91, 92, 93), (112, 96, 100), (113, 97, 106),
                      (114, 98, 109), (115, 99, 103), (130, 131, 132)])
BODY_1DOF = np.array([1, 3, 5, 7, 9, 11, 30, 31, 32, 33, 40, 41, 42, 43, 47, 48, 49, 50, 51, 52, 56, 57, 58, 59,
                      60, 61, 62, 63, 67, 68, 74, 75, 77, 78, 80, 81, 83, 84, 89, 90, 94, 95, 101, 102, 104, 105,
                      107, 108, 110, 111, 116, 117, 118, 119, 120, 121, 122, 123])
BODY_TRANS = np.arange(124, 130)
BODY_HAND = np.arange(62, 116)            # mhr_param_hand_idxs: zeroed (the hand PCA drives them)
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


def xyz_from_6d(c):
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


def body_cont_to_params(cont):
    """``[260]`` body cont → ``[133]`` body model parameters (hands and jaw zeroed)."""
    n3 = 6 * len(BODY_3DOF)
    e3 = xyz_from_6d(cont[:n3].reshape(-1, 6)).reshape(-1)
    sc = cont[n3:n3 + 2 * len(BODY_1DOF)].reshape(-1, 2)
    out = jnp.zeros(133, cont.dtype)
    out = out.at[BODY_3DOF.reshape(-1)].set(e3).at[BODY_1DOF].set(safe_atan2(sc[:, 0], sc[:, 1]))
    out = out.at[BODY_TRANS].set(cont[n3 + 2 * len(BODY_1DOF):])
    return out.at[BODY_HAND].set(0.0).at[130:].set(0.0)


def hand_cont_to_params(cont):
    """``[54]`` hand cont → ``[27]`` hand joint angles (``compact_cont_to_model_params_hand``)."""
    e3 = xyz_from_6d(cont[HAND_CONT_3].reshape(-1, 6)).reshape(-1)
    sc = cont[HAND_CONT_1].reshape(-1, 2)
    return jnp.zeros(27, cont.dtype).at[HAND_MP_3].set(e3).at[HAND_MP_1].set(safe_atan2(sc[:, 0], sc[:, 1]))


@dataclasses.dataclass
class Sam3dBuffers:
    """SAM 3D Body's fixed MHR-head buffers (numpy)."""

    scale_mean: np.ndarray          # [68]
    scale_comps: np.ndarray         # [28, 68]
    hand_pose_mean: np.ndarray      # [54]
    hand_pose_comps: np.ndarray     # [54, 54]
    hand_joint_idxs_left: np.ndarray   # [27] into the 136 pose model parameters
    hand_joint_idxs_right: np.ndarray  # [27]
    keypoint_mapping: np.ndarray | None = None  # [308, V + J] dense, or None


class MHRBody(eqx.Module):
    """The MHR body driven by SAM 3D Body's outputs: the body-model interface (:mod:`distill.body_model`).

    ``forward(params [522])`` → :class:`distill.body.BodyOutput` in the camera frame, **mm** (MHR's
    cm × 10, y/z flipped, shifted by the ``cam`` slice ``(x/z, y/z, log z)``); ``log_scale`` holds
    the 68 MHR scales. The 308 keypoints are the keypoint map over ``[vertices; joints]`` (MHR-70 =
    the first 70).
    """

    asset: object                 # distill.mhr.MHRAsset
    scale_mean: jax.Array
    scale_comps: jax.Array
    hand_pose_mean: jax.Array
    hand_pose_comps: jax.Array
    hand_left: jax.Array
    hand_right: jax.Array
    layout: ParamLayout = eqx.field(static=True, default=LAYOUT)
    units = "mm"

    @property
    def faces(self):
        return self.asset.faces

    @property
    def n_keypoints(self) -> int:
        return self.asset.n_keypoints

    @property
    def n_vertices(self) -> int:
        return self.asset.n_vertices

    def model_params(self, params):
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

    def forward(self, params) -> BodyOutput:
        from distill import mhr

        identity, theta, expr = self.model_params(params)
        out = mhr.forward(self.asset, identity, theta, expr)
        kp = mhr.keypoints(self.asset, out.vertices, out.joints)
        flip = jnp.asarray([10.0, -10.0, -10.0], params.dtype)     # cm → mm, y/z flip
        c = params[self.layout.slice("cam")]
        tz = jnp.exp(c[2])
        t = jnp.stack([c[0] * tz, c[1] * tz, tz])
        D = jnp.diag(jnp.asarray([1.0, -1.0, -1.0], params.dtype))
        return BodyOutput(out.vertices * flip + t, out.joints * flip + t, kp * flip + t,
                          jnp.einsum("ab,jbc->jac", D, out.joint_rotations), theta[136:])


def make_body(asset, buffers: Sam3dBuffers | None, dtype=jnp.float32) -> MHRBody:
    """An :class:`MHRBody` from an :class:`distill.mhr.MHRAsset` and SAM 3D Body's buffers (the
    keypoint map comes from the asset, else from ``buffers.keypoint_mapping``)."""
    if buffers is None:
        raise InputError(None, "the MHR body needs SAM 3D Body's scale/hand PCA buffers: set "
                               "[model] head = \"sam3dbody:CKPT\" (or convert the asset with --sam3dbody CKPT)")
    if asset.kp_rows is None:
        km = buffers.keypoint_mapping
        if km is None:
            raise InputError(None, "no keypoint map: neither the MHR asset nor the SAM 3D Body checkpoint has one")
        if km.shape[1] != asset.n_vertices + asset.n_joints:
            raise InputError(None, f"SAM 3D Body keypoint_mapping is {km.shape}, the MHR asset has "
                                   f"{asset.n_vertices} vertices + {asset.n_joints} joints")
        r, c = np.nonzero(km)
        asset = dataclasses.replace(asset, kp_rows=jnp.asarray(r, jnp.int32), kp_cols=jnp.asarray(c, jnp.int32),
                                    kp_weights=jnp.asarray(km[r, c], dtype), n_keypoints=int(km.shape[0]))
    f = lambda a: jnp.asarray(np.asarray(a), dtype)  # noqa: E731
    return MHRBody(asset, f(buffers.scale_mean), f(buffers.scale_comps), f(buffers.hand_pose_mean),
                   f(buffers.hand_pose_comps), jnp.asarray(buffers.hand_joint_idxs_left, jnp.int32),
                   jnp.asarray(buffers.hand_joint_idxs_right, jnp.int32))


# ---- the heads ----------------------------------------------------------------------------------


def _ffn(layers, x):
    for lin in layers[:-1]:
        x = jax.nn.relu(lin(x))
    return layers[-1](x)


class SAM3DHead(eqx.Module):
    """``MHRHead.proj`` + ``init_pose`` and ``PerspectiveHead.proj`` + ``init_camera``.

    ``head(token [D]) → [522]`` = ``(init_pose + pose(token), init_camera + camera(token))``; the
    last 3 entries are SAM 3D Body's raw camera ``(s, tx, ty)`` until :meth:`resolve_camera`
    turns them into the body's ``(x/z, y/z, log z)``.
    """

    pose: list
    camera: list
    init_pose: jax.Array
    init_camera: jax.Array
    layout: ParamLayout = eqx.field(static=True, default=LAYOUT)

    def __call__(self, token):
        return jnp.concatenate([self.init_pose + _ffn(self.pose, token), self.init_camera + _ffn(self.camera, token)])

    @property
    def token_dim(self) -> int:
        return int(self.pose[0].weight.shape[1])

    @property
    def hidden(self) -> int:
        return int(self.pose[0].weight.shape[0])

    def resolve_camera(self, params, K, crop_hw):
        """Raw ``(s, tx, ty)`` → ``(x/z, y/z, log z)`` (mm) for the crop with intrinsics ``K`` and size
        ``crop_hw``; ``tz`` is clamped to ≥ 1 mm before the log (a body at or behind the camera)."""
        H, W = crop_hw
        s, tx, ty = -params[N_POSE], params[N_POSE + 1], -params[N_POSE + 2]
        b = W * s + 1e-8
        tz = 2.0 * K[0, 0] / b
        x = tx + 2.0 * ((W - 1) / 2.0 - K[0, 2]) / b
        y = ty + 2.0 * ((H - 1) / 2.0 - K[1, 2]) / b
        tzc = jnp.maximum(tz, 1e-3)
        return params.at[N_POSE:].set(jnp.stack([x / tzc, y / tzc, jnp.log(1000.0 * tzc)]))

    def trainable_mask(self, train_shape_scale: bool):
        """Pytree of bools like the head (True = may change): shape/scale rows frozen unless asked."""
        from distill.head import output_row_mask

        rows = jnp.asarray(output_row_mask(self.layout, train_shape_scale)[:N_POSE])
        full = jax.tree_util.tree_map(lambda a: jnp.ones(a.shape, bool), eqx.filter(self, eqx.is_array))
        last = self.pose[-1]
        return eqx.tree_at(lambda h: (h.pose[-1].weight, h.pose[-1].bias, h.init_pose), full,
                           (jnp.broadcast_to(rows[:, None], last.weight.shape), rows, rows))


def _linear(w, b):
    lin = eqx.nn.Linear(w.shape[1], w.shape[0], key=jax.random.PRNGKey(0))
    return eqx.tree_at(lambda m: (m.weight, m.bias), lin, (jnp.asarray(w, jnp.float32), jnp.asarray(b, jnp.float32)))


def _ffn_from(sd: dict, prefix: str, path) -> list:
    layers, i = [], 0
    while f"{prefix}.layers.{i}.0.weight" in sd:
        layers.append(_linear(sd[f"{prefix}.layers.{i}.0.weight"], sd[f"{prefix}.layers.{i}.0.bias"]))
        i += 1
    if f"{prefix}.layers.{i}.weight" not in sd:
        raise InputError(path, f"SAM 3D Body checkpoint lacks {prefix}.layers.{i}.weight")
    layers.append(_linear(sd[f"{prefix}.layers.{i}.weight"], sd[f"{prefix}.layers.{i}.bias"]))
    for a, b in zip(layers[:-1], layers[1:]):
        if a.weight.shape[0] != b.weight.shape[1]:
            raise InputError(path, f"{prefix}: layer widths do not chain ({a.weight.shape} → {b.weight.shape})")
    return layers


def read_state_dict(path) -> dict:
    """A checkpoint's state dict as numpy arrays (safetensors, npz, or torch with the extra)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "SAM 3D Body checkpoint not found")
    try:
        if p.suffix == ".safetensors":
            from safetensors.numpy import load_file

            sd = dict(load_file(str(p)))
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                sd = {k: np.asarray(z[k]) for k in z.files}
        else:
            try:
                import torch
            except ImportError:
                raise InputError(p, "a torch checkpoint needs the 'torch' extra (pip install mvbench[torch]); "
                                    "or convert it to .safetensors") from None
            obj = torch.load(str(p), map_location="cpu", weights_only=True)
            for key in ("state_dict", "model"):
                if isinstance(obj, dict) and key in obj and isinstance(obj[key], dict):
                    obj = obj[key]
            sd = {k: v.detach().cpu().numpy() for k, v in obj.items() if hasattr(v, "detach")}
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        raise InputError(p, f"unreadable SAM 3D Body checkpoint ({type(exc).__name__}: {exc})") from None
    for pre in ("module.", "model."):
        if sd and all(k.startswith(pre) for k in sd):
            sd = {k[len(pre):]: v for k, v in sd.items()}
    return sd


def load_checkpoint(path) -> tuple[SAM3DHead, Sam3dBuffers]:
    """The pose + camera heads and the MHR-head buffers of a SAM 3D Body checkpoint (table above)."""
    sd = read_state_dict(path)
    for k in ("init_pose.weight", "init_camera.weight", "head_pose.scale_mean", "head_pose.scale_comps",
              "head_pose.hand_pose_mean", "head_pose.hand_pose_comps", "head_pose.hand_joint_idxs_left",
              "head_pose.hand_joint_idxs_right"):
        if k not in sd:
            raise InputError(path, f"not a SAM 3D Body checkpoint: no {k!r}")
    pose, cam = _ffn_from(sd, "head_pose.proj", path), _ffn_from(sd, "head_camera.proj", path)
    ip, ic = np.asarray(sd["init_pose.weight"]).reshape(-1), np.asarray(sd["init_camera.weight"]).reshape(-1)
    if pose[-1].weight.shape[0] != N_POSE or ip.shape != (N_POSE,):
        raise InputError(path, f"pose head gives {pose[-1].weight.shape[0]} outputs / init_pose {ip.shape}; expected {N_POSE}")
    if cam[-1].weight.shape[0] != 3 or ic.shape != (3,):
        raise InputError(path, "camera head must give 3 outputs (s, tx, ty)")
    if pose[0].weight.shape[1] != cam[0].weight.shape[1]:
        raise InputError(path, "pose and camera heads take tokens of different widths")
    head = SAM3DHead(pose, cam, jnp.asarray(ip, jnp.float32), jnp.asarray(ic, jnp.float32))
    g = lambda k: np.asarray(sd[f"head_pose.{k}"])  # noqa: E731
    km = g("keypoint_mapping").astype(np.float32) if "head_pose.keypoint_mapping" in sd else None
    buf = Sam3dBuffers(g("scale_mean"), g("scale_comps"), g("hand_pose_mean"), g("hand_pose_comps"),
                       g("hand_joint_idxs_left").astype(np.int64), g("hand_joint_idxs_right").astype(np.int64), km)
    if buf.scale_comps.shape != (28, buf.scale_mean.shape[0]) or buf.hand_pose_comps.shape != (54, 54):
        raise InputError(path, "scale_comps / hand_pose_comps have unexpected shapes")
    return head, buf


def head_state_dict(head: SAM3DHead, buffers: Sam3dBuffers | None = None) -> dict:
    """The inverse of :func:`load_checkpoint` (numpy state dict with SAM 3D Body's key names)."""
    sd = {}
    for prefix, layers in (("head_pose.proj", head.pose), ("head_camera.proj", head.camera)):
        for i, lin in enumerate(layers):
            key = f"{prefix}.layers.{i}" + ("" if i == len(layers) - 1 else ".0")
            sd[f"{key}.weight"], sd[f"{key}.bias"] = np.asarray(lin.weight), np.asarray(lin.bias)
    sd["init_pose.weight"], sd["init_camera.weight"] = np.asarray(head.init_pose)[None], np.asarray(head.init_camera)[None]
    if buffers is not None:
        for f in dataclasses.fields(buffers):
            v = getattr(buffers, f.name)
            if v is not None:
                sd[f"head_pose.{f.name}"] = np.asarray(v)
    return sd


def buffers_from_npz(z) -> Sam3dBuffers | None:
    """SAM 3D Body buffers stored in an MHR asset npz (keys ``s3d_<name>``), or None."""
    names = [f.name for f in dataclasses.fields(Sam3dBuffers)]
    if not all(f"s3d_{n}" in z for n in names[:-1]):
        return None
    return Sam3dBuffers(**{n: (np.asarray(z[f"s3d_{n}"]) if f"s3d_{n}" in z else None) for n in names})


def zero_pose_init() -> np.ndarray:
    """``[519]`` SAM 3D Body's zero-pose initial estimate (``MHRHead.get_zero_pose_init``): identity
    6D rotation, every body joint at angle 0 (6D identity, (sin, cos) = (0, 1)), zeros elsewhere."""
    v = np.zeros(N_POSE, np.float32)
    v[:6] = [1, 0, 0, 0, 1, 0]
    n3 = len(BODY_3DOF)
    v[6:6 + 6 * n3] = np.tile([1, 0, 0, 0, 1, 0], n3)
    v[6 + 6 * n3:6 + 6 * n3 + 2 * len(BODY_1DOF)] = np.tile([0, 1], len(BODY_1DOF))
    return v


def load_body_spec(asset_path: str | os.PathLike, buffers: Sam3dBuffers | None, dtype=jnp.float32) -> MHRBody:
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
        hand0[i:i + 2 * k] = [1, 0, 0, 0, 1, 0] if k == 3 else np.tile([0.0, 1.0], k)
        i += 2 * k
    return Sam3dBuffers(np.zeros(68, np.float32), rng.normal(0, 0.05, (28, 68)).astype(np.float32), hand0,
                        np.eye(54, dtype=np.float32), np.arange(68, 95), np.arange(95, 122))


def synthetic_head(token_dim: int = 1024, seed: int = 0, f_over_w: float = 1.5, tz_m: float = 2.5) -> SAM3DHead:
    """A randomly initialised SAM 3D Body head of the real shapes (``hidden = token_dim // 8``), its
    initial estimate the zero pose at ``tz_m`` for a crop with ``f / W = f_over_w`` (benchmarks)."""
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    h = token_dim // 8

    def lin(key, i, o, scale):
        m = eqx.nn.Linear(i, o, key=key)
        return eqx.tree_at(lambda l: (l.weight, l.bias), m, (m.weight * scale, jnp.zeros(o)))

    cam0 = jnp.asarray([-2.0 * f_over_w / tz_m, 0.0, 0.0])     # s' = −s = 2 f / (W tz)
    return SAM3DHead([lin(k[0], token_dim, h, 1.0), lin(k[1], h, N_POSE, 1e-2)],
                     [lin(k[2], token_dim, h, 1.0), lin(k[3], h, 3, 1e-3)], jnp.asarray(zero_pose_init()), cam0)
