"""The Momentum Human Rig (MHR) in JAX, on an ``.npz`` asset (jit-able and differentiable).

The equations are those of the official ``mhr`` package (PyPI, ``mhr/mhr.py``, ``mhr/io.py``,
``mhr/utils.py``) and the ``pymomentum.torch.character`` modules it drives; this module is an
independent implementation of them. Units are MHR's: **centimetres**.

With model parameters ``θ [P]`` (MHR: 204 = 3 translation + 3 rotation + 130 joint parameters + 68
skeletal scales), identity coefficients ``β [45]`` and expression coefficients ``ψ [72]``:

1. parameter transform: joint parameters ``q = T θ`` (``T [J·7, P]``); per joint
   ``q_j = (tx, ty, tz, rx, ry, rz, σ)``;
2. local transforms: ``t_j = (tx, ty, tz) + offset_j``, ``R_j = P_j · Rz(rz) Ry(ry) Rx(rx)``
   (``P_j`` the joint's pre-rotation), scale ``s_j = 2^σ``;
3. forward kinematics (similarity transforms): root = local;
   ``t = t_par + s_par R_par t_j``, ``R = R_par R_j``, ``s = s_par s_j``;
4. rest shape: ``v₀ = base + β·identity_basis + ψ·expression_basis``;
5. pose correctives (when the asset has them): features ``f = 6D(Rz Ry Rx of joints 2…J−1)`` with
   the identity's 6D subtracted (6D = first two columns, so entries 0 and 4 minus 1), ``h =
   ReLU(W f)`` with ``W`` sparse ``[H, 6(J−2)]`` (``(out, in)`` index pairs), offsets ``Δ = h ·
   components [H, V, 3]``; ``v₁ = v₀ + Δ``;
6. linear blend skinning: ``v = Σ_k w_vk (G_j ∘ B_j⁻¹)(v₁)`` with ``G_j`` the global transform and
   ``B_j⁻¹`` the inverse bind pose (a similarity transform too), ``j = skin_indices[v, k]``.

Asset ``.npz`` keys (``format`` = ``"mhr-npz"``, ``format_version`` = 1; written by
:mod:`distill.convert_mhr` from the official assets, or by :func:`make_synthetic_asset`):

| key | shape | meaning |
| --- | --- | --- |
| ``parents`` | ``[J]`` int | parent joint (−1 root; every parent index < its child's) |
| ``joint_offsets`` | ``[J,3]`` | translation offsets, cm |
| ``joint_prerotations`` | ``[J,4]`` | pre-rotation quaternions ``(x, y, z, w)`` |
| ``parameter_transform`` | ``[J·7, P]`` | model → joint parameters (blendshape columns dropped) |
| ``inverse_bind_pose`` | ``[J,8]`` | ``(t[3], q xyzw[4], s[1])`` per joint |
| ``skin_indices``, ``skin_weights`` | ``[V,K]`` | LBS influences (weights of a row sum to 1) |
| ``base_shape`` | ``[V,3]`` | rest vertices, cm |
| ``identity_basis`` | ``[S,V,3]`` | identity blendshapes (MHR: 45) |
| ``expression_basis`` | ``[E,V,3]`` | face expression blendshapes (MHR: 72) |
| ``faces`` | ``[F,3]`` int | triangles |
| ``corr_indices`` | ``[2,N]`` int | optional: sparse layer's (out, in) pairs |
| ``corr_weights`` | ``[N]`` | optional: their weights |
| ``corr_components`` | ``[H,V,3]`` | optional: the linear layer to vertex offsets |
| ``kp_rows``, ``kp_cols``, ``kp_weights`` | ``[N]`` | optional: keypoint map over ``[vertices; joints]`` (SAM 3D Body's 308 × (V + J)) |
| ``n_keypoints`` | ``[]`` int | rows of the keypoint map |
| ``lod`` | ``[]`` int | level of detail (−1 synthetic) |
"""

from __future__ import annotations

import dataclasses
import os
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from distill.body import _levels
from mvbench.io import save_npz
from mvbench.errors import InputError
from mvbench.rotations import euler_xyz_to_matrix, quat_to_matrix

FORMAT = "mhr-npz"
FORMAT_VERSION = 1
N_IDENTITY, N_EXPRESSION, N_MODEL_PARAMS = 45, 72, 204
LN2 = float(np.log(2.0))

_REQUIRED = (
    "parents",
    "joint_offsets",
    "joint_prerotations",
    "parameter_transform",
    "inverse_bind_pose",
    "skin_indices",
    "skin_weights",
    "base_shape",
    "identity_basis",
    "expression_basis",
    "faces",
)
_INT = {"parents", "skin_indices", "faces", "corr_indices", "kp_rows", "kp_cols"}


class MHRAsset(eqx.Module):
    """An MHR asset; arrays are pytree leaves, the joint tree is static. Fields as in the module table."""

    joint_offsets: jax.Array
    joint_prerotations: jax.Array
    parameter_transform: jax.Array
    inverse_bind_pose: jax.Array
    skin_indices: jax.Array
    skin_weights: jax.Array
    base_shape: jax.Array
    identity_basis: jax.Array
    expression_basis: jax.Array
    faces: jax.Array
    corr_indices: jax.Array | None
    corr_weights: jax.Array | None
    corr_components: jax.Array | None
    kp_rows: jax.Array | None
    kp_cols: jax.Array | None
    kp_weights: jax.Array | None
    parents: tuple = eqx.field(static=True)
    n_keypoints: int = eqx.field(static=True, default=0)
    lod: int = eqx.field(static=True, default=-1)

    @property
    def n_joints(self) -> int:
        return len(self.parents)

    @property
    def n_vertices(self) -> int:
        return self.base_shape.shape[0]

    @property
    def has_correctives(self) -> bool:
        return self.corr_components is not None

    def astype(self, dtype: jnp.dtype) -> "MHRAsset":
        return jax.tree_util.tree_map(
            lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, self
        )


def make_asset(arrays: dict[str, np.ndarray], dtype: jnp.dtype = jnp.float32, lod: int = -1) -> MHRAsset:
    """Build an :class:`MHRAsset` from numpy arrays (keys of the module table)."""
    parents = tuple(int(p) for p in np.asarray(arrays["parents"]))
    if parents[0] != -1 or any(p >= j for j, p in enumerate(parents)):
        raise ValueError("parents must be topologically ordered with the root first")

    def conv(k):
        if k not in arrays or arrays[k] is None:
            return None
        return jnp.asarray(np.asarray(arrays[k]), dtype=jnp.int32 if k in _INT else dtype)

    opt = ("corr_indices", "corr_weights", "corr_components", "kp_rows", "kp_cols", "kp_weights")
    n_kp = int(arrays.get("n_keypoints", 0)) if arrays.get("kp_rows") is not None else 0
    return MHRAsset(
        **{k: conv(k) for k in _REQUIRED if k != "parents"},
        **{k: conv(k) for k in opt},
        parents=parents,
        n_keypoints=n_kp,
        lod=int(lod),
    )


def save_asset(asset: MHRAsset | dict, path: str | os.PathLike) -> None:
    """Write an asset ``.npz`` (atomic)."""
    if isinstance(asset, MHRAsset):
        d = {k: getattr(asset, k) for k in _REQUIRED if k != "parents"}
        d.update(
            {
                k: getattr(asset, k)
                for k in (
                    "corr_indices",
                    "corr_weights",
                    "corr_components",
                    "kp_rows",
                    "kp_cols",
                    "kp_weights",
                )
            }
        )
        d["parents"] = np.asarray(asset.parents)
        d["n_keypoints"], d["lod"] = asset.n_keypoints, asset.lod
    else:
        d = dict(asset)
    out = {k: np.asarray(v) for k, v in d.items() if v is not None}
    out["format"], out["format_version"] = np.asarray(FORMAT), np.int64(FORMAT_VERSION)
    save_npz(path, **out)


def load_asset(path: str | os.PathLike, dtype: jnp.dtype = jnp.float32, correctives: bool = True) -> MHRAsset:
    """Read an asset ``.npz``; a missing key or inconsistent shape raises :class:`InputError`."""
    try:
        z = dict(np.load(path, allow_pickle=False))
    except OSError as e:
        raise InputError(path, f"cannot read MHR asset ({e.strerror or e})") from None
    except ValueError:  # numpy's word for a file that is no .npz
        raise InputError(path, "cannot read MHR asset (not an .npz file)") from None
    if str(z.get("format", "")) != FORMAT:
        raise InputError(
            path,
            f"not an MHR asset (format {str(z.get('format', '?'))!r}, expected {FORMAT!r}; "
            "convert the official assets with `mvbench distill convert-mhr`)",
        )
    missing = [k for k in _REQUIRED if k not in z]
    if missing:
        raise InputError(path, f"MHR asset lacks keys {missing}")
    J, V = z["parents"].shape[0], z["base_shape"].shape[0]
    checks = [
        (z["parameter_transform"].shape[0] == 7 * J, "parameter_transform rows != 7 × joints"),
        (z["joint_offsets"].shape == (J, 3), "joint_offsets is not [J, 3]"),
        (z["joint_prerotations"].shape == (J, 4), "joint_prerotations is not [J, 4]"),
        (z["inverse_bind_pose"].shape == (J, 8), "inverse_bind_pose is not [J, 8]"),
        (
            z["skin_indices"].shape[0] == V and z["skin_weights"].shape == z["skin_indices"].shape,
            "skin_indices / skin_weights are not [V, K]",
        ),
        (int(z["skin_indices"].max(initial=0)) < J, "skin index past the joints"),
        (z["identity_basis"].shape[1:] == (V, 3), "identity_basis is not [S, V, 3]"),
        (z["expression_basis"].shape[1:] == (V, 3), "expression_basis is not [E, V, 3]"),
        (int(z["faces"].max(initial=0)) < V, "faces index past the vertices"),
    ]
    if "corr_components" in z:
        checks += [
            (z["corr_components"].shape[1:] == (V, 3), "corr_components is not [H, V, 3]"),
            (int(z["corr_indices"][1].max(initial=0)) < 6 * (J - 2), "corrective input index past 6 (J − 2)"),
            (
                int(z["corr_indices"][0].max(initial=0)) < z["corr_components"].shape[0],
                "corrective hidden index past the components",
            ),
        ]
    if "kp_rows" in z:
        checks.append(
            (int(z["kp_cols"].max(initial=0)) < V + J, "keypoint map column past [vertices; joints]")
        )
    for ok, problem in checks:
        if not ok:
            raise InputError(path, problem)
    if not correctives:
        for k in ("corr_indices", "corr_weights", "corr_components"):
            z.pop(k, None)
    return make_asset(z, dtype=dtype, lod=int(z.get("lod", -1)))


# ---- forward ------------------------------------------------------------------------------------


class MHROutput(NamedTuple):
    """MHR posed outputs, cm (MHR's own frame): vertices ``[V,3]``, joint positions ``[J,3]``, joint
    world rotations ``[J,3,3]`` and scales ``[J]``, the joint parameters ``[J,7]``.

    ``joint_rotations`` are the official skeleton state's rotations ``R`` (SAM 3D Body's
    ``joint_global_rots``); :class:`distill.sam3dbody.MHRBody` returns ``diag(1, −1, −1) · R``, the
    camera frame of its y/z-flipped vertices."""

    vertices: jax.Array
    joints: jax.Array
    joint_rotations: jax.Array
    joint_scales: jax.Array
    joint_params: jax.Array


def skeleton_state(
    asset: MHRAsset, joint_params: Float[Array, "J 7"]
) -> tuple[Float[Array, "J 3"], Float[Array, "J 3 3"], Float[Array, " J"]]:
    """Joint parameters ``[J,7]`` → global ``(t [J,3], R [J,3,3], s [J])`` (FK, vectorised per tree level)."""
    t_loc = joint_params[:, :3] + asset.joint_offsets
    R_loc = quat_to_matrix(asset.joint_prerotations) @ euler_xyz_to_matrix(joint_params[:, 3:6])
    s_loc = jnp.exp(LN2 * joint_params[:, 6])
    t, R, s = t_loc, R_loc, s_loc
    par = np.asarray(asset.parents)
    for idx in _levels(asset.parents):
        p = par[idx]
        t = t.at[idx].set(t[p] + s[p, None] * jnp.einsum("jab,jb->ja", R[p], t_loc[idx]))
        R = R.at[idx].set(R[p] @ R_loc[idx])
        s = s.at[idx].set(s[p] * s_loc[idx])
    return t, R, s


def pose_correctives(asset: MHRAsset, joint_params: Float[Array, "J 7"]) -> Float[Array, "V 3"]:
    """``[V,3]`` corrective offsets, cm (zeros when the asset has none)."""
    if not asset.has_correctives:
        return jnp.zeros_like(asset.base_shape)
    Rf = euler_xyz_to_matrix(joint_params[2:, 3:6])  # [J-2,3,3]
    f = jnp.concatenate([Rf[..., :, 0], Rf[..., :, 1]], -1)  # [J-2,6]
    f = (f - jnp.asarray([1.0, 0, 0, 0, 1.0, 0], f.dtype)).reshape(-1)
    out, inp = asset.corr_indices[0], asset.corr_indices[1]
    H = asset.corr_components.shape[0]
    h = jax.nn.relu(jax.ops.segment_sum(asset.corr_weights * f[inp], out, num_segments=H))
    # one [H] × [H, V·3] product (a reshape of the contiguous components is free); the 3-index einsum
    # made XLA copy the whole component tensor in the backward pass (measured: 642 MB temp, ~50× slower)
    C = asset.corr_components
    return (h @ C.reshape(C.shape[0], -1)).reshape(C.shape[1], 3)


def skin(
    asset: MHRAsset,
    rest_vertices: Float[Array, "V 3"],
    t: Float[Array, "J 3"],
    R: Float[Array, "J 3 3"],
    s: Float[Array, " J"],
) -> Float[Array, "V 3"]:
    """Linear blend skinning of ``rest_vertices [V,3]`` by the global state, through the inverse bind pose."""
    ib = asset.inverse_bind_pose
    R_ib, t_ib, s_ib = quat_to_matrix(ib[:, 3:7]), ib[:, :3], ib[:, 7]
    A = (s * s_ib)[:, None, None] * (R @ R_ib)  # [J,3,3]
    b = t + s[:, None] * jnp.einsum("jab,jb->ja", R, t_ib)  # [J,3]
    idx, w = asset.skin_indices, asset.skin_weights
    Av = jnp.einsum("vk,vkab->vab", w, A[idx])
    bv = jnp.einsum("vk,vka->va", w, b[idx])
    return jnp.einsum("vab,vb->va", Av, rest_vertices) + bv


def forward(
    asset: MHRAsset,
    identity: Float[Array, " 45"],
    model_params: Float[Array, " 204"],
    expression: Float[Array, " 72"] | None = None,
    *,
    correctives: bool = True,
) -> MHROutput:
    """MHR's forward for one body: ``identity [S]``, ``model_params [P]``, ``expression [E]`` (None = 0) → cm."""
    jp = (asset.parameter_transform @ model_params).reshape(asset.n_joints, 7)
    t, R, s = skeleton_state(asset, jp)
    rest = asset.base_shape + jnp.einsum("s,svd->vd", identity, asset.identity_basis)
    if expression is not None:
        rest = rest + jnp.einsum("e,evd->vd", expression, asset.expression_basis)
    if correctives:
        rest = rest + pose_correctives(asset, jp)
    return MHROutput(skin(asset, rest, t, R, s), t, R, s, jp)


def keypoints(
    asset: MHRAsset, vertices: Float[Array, "V 3"], joints: Float[Array, "J 3"]
) -> Float[Array, "K 3"]:
    """``[K,3]`` = the asset's keypoint map over ``[vertices; joints]``."""
    if asset.kp_rows is None:
        raise ValueError("this MHR asset has no keypoint map")
    X = jnp.concatenate([vertices, joints], 0)
    return jax.ops.segment_sum(
        asset.kp_weights[:, None] * X[asset.kp_cols], asset.kp_rows, num_segments=asset.n_keypoints
    )


# ---- synthetic assets (tests, benchmarks) -------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SyntheticSizes:
    """The sizes of a synthetic MHR asset (:func:`make_synthetic_asset`); counts, no units.

    Attributes:
        n_joints: joints ``J``.
        n_vertices: mesh vertices ``V``.
        n_faces: triangles (None: ``2 V``).
        n_params: model parameters ``P`` (MHR: 204).
        n_identity: identity blendshapes (MHR: 45).
        n_expression: expression blendshapes (MHR: 72).
        n_skin: skinning influences per vertex (at most ``J``).
        hidden_per_joint: corrective hidden units per joint.
        n_keypoints: rows of the keypoint map (0: no map).
    """

    n_joints: int = 12
    n_vertices: int = 300
    n_faces: int | None = None
    n_params: int = N_MODEL_PARAMS
    n_identity: int = N_IDENTITY
    n_expression: int = N_EXPRESSION
    n_skin: int = 4
    hidden_per_joint: int = 4
    n_keypoints: int = 308


#: MHR LOD1's sizes (:func:`make_lod1_sized_asset`): 127 joints, 18,439 vertices, 36,874 faces, 8
#: skin influences, 24 corrective hidden units per joint
LOD1_SIZES = SyntheticSizes(n_joints=127, n_vertices=18439, n_faces=36874, n_skin=8, hidden_per_joint=24)


def make_synthetic_asset(
    seed: int = 0,
    sizes: SyntheticSizes = SyntheticSizes(),
    correctives: bool = True,
    dtype: jnp.dtype = np.float32,
) -> dict:
    """A random but valid MHR-format asset (numpy dict, cm) of ``sizes``: a joint chain-tree with
    pre-rotations and bind pose, a parameter transform whose first 3 columns translate the root, 3
    rotate it and the last ``J`` columns drive per-joint log2-scales (the rest random sparse pose
    columns), nearest-joint skinning, blendshapes, a corrective layer with the block sparsity of
    MHR's (each joint's 6 features feed its own ``hidden_per_joint`` hidden units), and a keypoint
    map (each keypoint the mean of 3 vertices; the last rows pick joints). For tests and LOD-sized
    benchmarks, not anatomy."""
    rng = np.random.default_rng(seed)
    J, V, P = sizes.n_joints, sizes.n_vertices, sizes.n_params
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, J)])
    offsets = rng.normal(0, 8.0, (J, 3))
    offsets[0] = rng.normal(0, 2.0, 3)
    q = rng.normal(size=(J, 4)) * np.array([0.2, 0.2, 0.2, 1.0])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    T = np.zeros((7 * J, P))
    T[0:3, 0:3] = np.eye(3)
    T[3:6, 3:6] = np.eye(3)
    n_scale = min(J, max(P - 6 - 6, 0))
    for j in range(n_scale):  # scales: last columns
        T[7 * j + 6, P - n_scale + j] = 1.0
    pose_cols = np.arange(6, P - n_scale)
    for j in range(1, J):  # pose: each rotation dof from 1–2 random pose columns
        for d in range(3, 6):
            cols = rng.choice(pose_cols, size=int(rng.integers(1, 3)), replace=False)
            T[7 * j + d, cols] = rng.uniform(0.5, 1.5, len(cols))
        if rng.random() < 0.3:  # a few translation dofs
            T[7 * j + int(rng.integers(0, 3)), rng.choice(pose_cols)] = rng.uniform(0.5, 2.0)
    # rest pose joint positions (zero params) → bind pose = inverse of the rest global state
    tj, Rj, sj = _np_fk(parents, offsets, q, np.zeros((J, 7)))
    Rinv = np.transpose(Rj, (0, 2, 1))
    ib_t = -np.einsum("jab,jb->ja", Rinv, tj) / sj[:, None]
    ib_q = np.stack([_np_matrix_to_quat(r) for r in Rinv])
    ib = np.concatenate([ib_t, ib_q, (1.0 / sj)[:, None]], 1)
    # mesh: points around the joints
    owner = rng.integers(0, J, V)
    verts = tj[owner] + rng.normal(0, 4.0, (V, 3))
    d = np.linalg.norm(verts[:, None] - tj[None], axis=-1)
    K = min(sizes.n_skin, J)
    sidx = np.argsort(d, axis=1)[:, :K]
    w = np.exp(-np.take_along_axis(d, sidx, 1) / 5.0) + 1e-3
    w /= w.sum(1, keepdims=True)
    F = sizes.n_faces if sizes.n_faces is not None else 2 * V
    faces = np.stack([rng.integers(0, V, F), rng.integers(0, V, F), rng.integers(0, V, F)], -1)
    out = dict(
        parents=parents,
        joint_offsets=offsets,
        joint_prerotations=q,
        parameter_transform=T,
        inverse_bind_pose=ib,
        skin_indices=sidx,
        skin_weights=w,
        base_shape=verts,
        identity_basis=rng.normal(0, 0.5, (sizes.n_identity, V, 3)),
        expression_basis=rng.normal(0, 0.2, (sizes.n_expression, V, 3)),
        faces=faces,
        lod=-1,
    )
    if correctives:
        Hj = sizes.hidden_per_joint
        n_in = 6 * (J - 2)
        rows = np.repeat(np.arange((J - 2) * Hj), 6)
        cols = np.repeat(np.arange(J - 2), Hj * 6) * 6 + np.tile(np.arange(6), (J - 2) * Hj)
        out["corr_indices"] = np.stack([rows, cols])
        out["corr_weights"] = rng.normal(0, 1.0, rows.shape[0])
        out["corr_components"] = rng.normal(0, 0.3, ((J - 2) * Hj, V, 3))
        assert int(cols.max()) < n_in
    n_keypoints = sizes.n_keypoints
    if n_keypoints:
        r = np.repeat(np.arange(n_keypoints), 3)
        c = rng.integers(0, V, 3 * n_keypoints)
        c[-9:] = V + rng.integers(0, J, 9)  # the last 3 keypoints are joints
        out.update(kp_rows=r, kp_cols=c, kp_weights=np.full(3 * n_keypoints, 1 / 3), n_keypoints=n_keypoints)
    return {
        k: (v.astype(dtype) if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v)
        for k, v in out.items()
    }


def make_lod1_sized_asset(seed: int = 0, correctives: bool = True) -> dict:
    """A synthetic asset at MHR LOD1 sizes: 18,439 vertices, 36,874 faces, 127 joints, 204 model
    parameters, 45 + 72 blendshapes, 8 skin influences, correctives 750 → 3000 → 18,439 × 3 (the
    official layer's sizes: 125 joints × 6D in, 125 × 24 hidden)."""
    from distill.body import uv_sphere

    a = make_synthetic_asset(seed, LOD1_SIZES, correctives=correctives)
    v, f = uv_sphere(103, 179)  # a closed mesh of exactly 18,439 V / 36,874 F, cm
    v = v * np.array([15.0, 35.0, 8.0])
    a["base_shape"], a["faces"] = v.astype(np.float32), f
    return a


def _np_matrix_to_quat(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()  # (x, y, z, w)


def _np_fk(parents, offsets, quats, jp):
    """Numpy FK used only to build synthetic bind poses."""
    from scipy.spatial.transform import Rotation

    J = len(parents)
    t = np.zeros((J, 3))
    R = np.zeros((J, 3, 3))
    s = np.zeros(J)
    for j in range(J):
        Rl = Rotation.from_quat(quats[j]).as_matrix() @ Rotation.from_euler("xyz", jp[j, 3:6]).as_matrix()
        tl, sl = jp[j, :3] + offsets[j], 2.0 ** jp[j, 6]
        p = parents[j]
        if p < 0:
            t[j], R[j], s[j] = tl, Rl, sl
        else:
            t[j], R[j], s[j] = t[p] + s[p] * R[p] @ tl, R[p] @ Rl, s[p] * sl
    return t, R, s


def check_against_official(path: str | os.PathLike) -> dict:
    """Compare the JAX forward with the official outputs stored in an asset by ``convert_mhr --check N``
    (``check_identity/model_params/expression`` inputs, ``check_vertices/joints`` outputs, cm).

    Returns:
        dict with ``n`` (parameter sets), ``max_vertex_cm``, ``max_joint_cm``.
    """
    asset = load_asset(path)  # first: a file that is no asset is refused in one line there
    with np.load(path, allow_pickle=False) as z:
        if "check_vertices" not in z.files:
            raise InputError(path, "no official reference outputs here (convert with --check N)")
        c = {k: np.asarray(z[k]) for k in z.files if k.startswith("check_")}
    fwd = jax.jit(jax.vmap(lambda b, t, e: forward(asset, b, t, e)[:2]))
    v, j = fwd(
        jnp.asarray(c["check_identity"]),
        jnp.asarray(c["check_model_params"]),
        jnp.asarray(c["check_expression"]),
    )
    return {
        "n": int(c["check_vertices"].shape[0]),
        "max_vertex_cm": float(np.max(np.abs(np.asarray(v) - c["check_vertices"]))),
        "max_joint_cm": float(np.max(np.abs(np.asarray(j) - c["check_joints"]))),
    }
