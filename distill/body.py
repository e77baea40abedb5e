"""The differentiable body: rig asset, forward kinematics, skinning and keypoints (JAX).

A rig's rest pose has every joint frame aligned with the body frame (x = body's left, y = up,
z = anterior, mm). With local joint rotations ``R_loc``, a global rotation ``R_g`` (body → camera),
a root translation ``t`` and per-group log-scales ``ℓ``:

* joints: ``p_0 = t + R_g (s_0 o_0)``, ``p_j = p_par + R_par (s_j o_j)``, ``R_j = R_par R_loc_j`` with
  ``s_j = exp(ℓ[joint_scale_group[j]])`` — scale changes bone lengths and never rotates;
* vertices (linear blend skinning with per-vertex scale):
  ``v = Σ_k w_vk (R_j (s_v (v_rest − J_rest_j)) + p_j)``, ``j = skin_indices[v, k]``,
  ``s_v = exp(ℓ[vertex_scale_group[v]])``, ``v_rest = template + β·shape_basis + ψ·expression_basis``,
  ``J_rest`` the unscaled rest joint positions (cumulative ``rest_offsets``);
* keypoints: a sparse linear map over ``[vertices; joints]`` (``(kp_rows, kp_cols, kp_weights)``
  triplets; columns ``≥ V`` address joints).

Rig asset ``.npz`` keys (``format_version`` = 1): ``template [V,3]`` f, ``faces [F,3]`` i,
``parents [J]`` i (−1 root, parent index < child), ``rest_offsets [J,3]``, ``dof [J]`` str
(root|ball|hinge|hand|fixed), ``hinge_axes [J,3]``, ``ball_joints``, ``hinge_joints`` (param order),
``hand_joints [2,H]`` i (left, right; −1 padding not allowed), ``hand_mean [2,H]``,
``hand_basis [2,C_h,H]``, ``skin_indices [V,K]`` i, ``skin_weights [V,K]`` (rows sum to 1; a dense
``[V,J]`` matrix is the case ``K = J``; MHR LOD1's 18,439 × 127 fits either way),
``shape_basis [S,V,3]``, ``expression_basis [E,V,3]``, ``scale_mean [G]``, ``scale_basis [C,G]``,
``joint_scale_group [J]`` i, ``vertex_scale_group [V]`` i, ``kp_rows, kp_cols [N]`` i,
``kp_weights [N]``, ``n_keypoints`` (308), ``layout_json`` (the :class:`ParamLayout`).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, NamedTuple, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from distill.params import ParamLayout, decode_pose
from mvbench.io import save_npz
from mvbench.errors import InputError

if TYPE_CHECKING:
    from distill.body_model import BodyModel

FORMAT_VERSION = 1
_ARRAYS = (
    "template",
    "faces",
    "rest_offsets",
    "skin_indices",
    "skin_weights",
    "shape_basis",
    "expression_basis",
    "scale_mean",
    "scale_basis",
    "joint_scale_group",
    "vertex_scale_group",
    "hand_mean",
    "hand_basis",
    "kp_rows",
    "kp_cols",
    "kp_weights",
    "hinge_axes",
)
_INT = {"faces", "skin_indices", "joint_scale_group", "vertex_scale_group", "kp_rows", "kp_cols"}


class BodyRig(eqx.Module):
    """A rig: arrays are pytree leaves, topology (tree, dof, param layout) is static.

    See the module docstring for the meaning and shapes of the fields.
    """

    template: jax.Array
    faces: jax.Array
    rest_offsets: jax.Array
    skin_indices: jax.Array
    skin_weights: jax.Array
    shape_basis: jax.Array
    expression_basis: jax.Array
    scale_mean: jax.Array
    scale_basis: jax.Array
    joint_scale_group: jax.Array
    vertex_scale_group: jax.Array
    hand_mean: jax.Array
    hand_basis: jax.Array
    kp_rows: jax.Array
    kp_cols: jax.Array
    kp_weights: jax.Array
    hinge_axes: jax.Array
    parents: tuple = eqx.field(static=True)
    dof: tuple = eqx.field(static=True)
    ball_joints: tuple = eqx.field(static=True)
    hinge_joints: tuple = eqx.field(static=True)
    hand_joints: tuple = eqx.field(static=True)
    layout: ParamLayout = eqx.field(static=True)
    n_keypoints: int = eqx.field(static=True, default=308)
    units = "mm"  # of :meth:`forward`'s outputs (the body-model interface, :mod:`distill.body_model`)

    def forward(self, params: Float[Array, " P"]) -> "BodyOutput":
        """The body-model interface: same as :func:`forward`."""
        return _forward_rig(self, params)

    @property
    def n_vertices(self) -> int:
        return self.template.shape[0]

    @property
    def n_joints(self) -> int:
        return len(self.parents)

    def astype(self, dtype: jnp.dtype) -> "BodyRig":
        """Copy with floating arrays cast to ``dtype`` (e.g. float64 for exactness tests)."""
        return jax.tree_util.tree_map(
            lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, self
        )


def make_rig(
    *,
    parents: Sequence[int],
    dof: Sequence[str],
    ball_joints: Sequence[int] | None = None,
    hinge_joints: Sequence[int] | None = None,
    hand_joints: tuple[Sequence[int], Sequence[int]] = ((), ()),
    n_keypoints: int = 308,
    dtype: jnp.dtype = jnp.float32,
    **arrays: np.ndarray,
) -> BodyRig:
    """Build a :class:`BodyRig` from numpy arrays (keys as in the module docstring); the layout
    is derived from the array sizes."""
    parents = tuple(int(p) for p in parents)
    dof = tuple(str(d) for d in dof)
    ball = tuple(
        int(j)
        for j in (ball_joints if ball_joints is not None else [i for i, d in enumerate(dof) if d == "ball"])
    )
    hinge = tuple(
        int(j)
        for j in (
            hinge_joints if hinge_joints is not None else [i for i, d in enumerate(dof) if d == "hinge"]
        )
    )
    hands = tuple(tuple(int(j) for j in h) for h in hand_joints)
    if any(p >= j for j, p in enumerate(parents)) or parents[0] != -1:
        raise ValueError("parents must be topologically ordered with the root first")
    out = {}
    for k in _ARRAYS:
        a = np.asarray(arrays[k])
        out[k] = jnp.asarray(a, dtype=jnp.int32 if k in _INT else dtype)
    layout = ParamLayout(
        n_ball=len(ball),
        n_hinge=len(hinge),
        n_shape=out["shape_basis"].shape[0],
        n_scale=out["scale_basis"].shape[0],
        n_hand=out["hand_basis"].shape[1],
        n_expr=out["expression_basis"].shape[0],
    )
    return BodyRig(
        **out,
        parents=parents,
        dof=dof,
        ball_joints=ball,
        hinge_joints=hinge,
        hand_joints=hands,
        layout=layout,
        n_keypoints=int(n_keypoints),
    )


class BodyOutput(NamedTuple):
    """Posed body in the camera frame, mm: vertices ``[V,3]``, joints ``[J,3]``, keypoints ``[K,3]``,
    joint world rotations ``[J,3,3]`` and the log-scales used ``[G]``."""

    vertices: jax.Array
    joints: jax.Array
    keypoints: jax.Array
    joint_rotations: jax.Array
    log_scale: jax.Array


def _levels(parents: tuple) -> list[np.ndarray]:
    depth = [0] * len(parents)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    return [np.array([j for j in range(len(parents)) if depth[j] == d]) for d in range(1, max(depth) + 1)]


def joint_transforms(
    rig: BodyRig,
    local_R: Float[Array, "J 3 3"],
    root_R: Float[Array, "3 3"],
    root_t: Float[Array, "3"],
    log_scale: Float[Array, " G"],
) -> tuple[Float[Array, "J 3"], Float[Array, "J 3 3"]]:
    """Forward kinematics, vectorised per tree level.

    Args:
        local_R: ``[J,3,3]`` local rotations (row 0 ignored); root_R ``[3,3]``; root_t ``[3]`` mm;
        log_scale ``[G]``.

    Returns:
        positions ``[J,3]`` mm and world rotations ``[J,3,3]``.
    """
    s = jnp.exp(log_scale)[rig.joint_scale_group]
    off = rig.rest_offsets * s[:, None]
    J = rig.n_joints
    rot = jnp.zeros((J, 3, 3), local_R.dtype).at[0].set(root_R)
    pos = jnp.zeros((J, 3), local_R.dtype).at[0].set(root_t + root_R @ off[0])
    par = np.asarray(rig.parents)
    for idx in _levels(rig.parents):
        p = par[idx]
        pos = pos.at[idx].set(pos[p] + jnp.einsum("jab,jb->ja", rot[p], off[idx]))
        rot = rot.at[idx].set(rot[p] @ local_R[idx])
    return pos, rot


def rest_joints(rig: BodyRig) -> Float[Array, "J 3"]:
    """``[J,3]`` unscaled rest joint positions in the body frame."""
    eye = jnp.broadcast_to(jnp.eye(3, dtype=rig.rest_offsets.dtype), (rig.n_joints, 3, 3))
    return joint_transforms(
        rig, eye, eye[0], jnp.zeros(3, rig.rest_offsets.dtype), jnp.zeros_like(rig.scale_mean)
    )[0]


def skin(
    rig: BodyRig,
    v_rest: Float[Array, "V 3"],
    pos: Float[Array, "J 3"],
    rot: Float[Array, "J 3 3"],
    log_scale: Float[Array, " G"],
) -> Float[Array, "V 3"]:
    """Linear blend skinning with per-vertex scale: ``v_rest [V,3]`` → posed ``[V,3]``."""
    J_rest = rest_joints(rig)
    idx, w = rig.skin_indices, rig.skin_weights
    s_v = jnp.exp(log_scale)[rig.vertex_scale_group][:, None]
    Rb = jnp.einsum("vk,vkab->vab", w, rot[idx])
    cb = jnp.einsum("vk,vka->va", w, jnp.einsum("jab,jb->ja", rot, J_rest)[idx])
    pb = jnp.einsum("vk,vka->va", w, pos[idx])
    return s_v * (jnp.einsum("vab,vb->va", Rb, v_rest) - cb) + pb


def keypoints_from(
    rig: BodyRig, vertices: Float[Array, "V 3"], joints: Float[Array, "J 3"]
) -> Float[Array, "K 3"]:
    """``[K,3]`` keypoints = sparse map over ``[vertices; joints]``."""
    X = jnp.concatenate([vertices, joints], 0)
    return jax.ops.segment_sum(
        rig.kp_weights[:, None] * X[rig.kp_cols], rig.kp_rows, num_segments=rig.n_keypoints
    )


def forward(rig: BodyModel, params: Float[Array, " P"]) -> BodyOutput:
    """Parameter vector ``[P]`` (see :mod:`distill.params`) → posed body in the camera frame, mm.

    ``rig`` is any body model (:class:`distill.body_model.BodyModel`); for a :class:`BodyRig` this is
    the procedural forward below, for another body its own ``forward``.
    NaN in ``params`` propagates to the outputs; nothing is clamped except the 6D/sin-cos
    normalisations, which are safe at zero.
    """
    if not isinstance(rig, BodyRig):
        return rig.forward(params)
    return _forward_rig(rig, params)


def _forward_rig(rig: BodyRig, params) -> BodyOutput:
    L = rig.layout
    local_R, root_R, root_t, log_scale = decode_pose(rig, params)
    v_rest = (
        rig.template
        + jnp.einsum("s,svd->vd", params[L.slice("shape")], rig.shape_basis)
        + jnp.einsum("e,evd->vd", params[L.slice("expression")], rig.expression_basis)
    )
    pos, rot = joint_transforms(rig, local_R, root_R, root_t, log_scale)
    verts = skin(rig, v_rest, pos, rot, log_scale)
    return BodyOutput(verts, pos, keypoints_from(rig, verts, pos), rot, log_scale)


# ---- asset I/O --------------------------------------------------------------------------------


def save_rig(rig: BodyRig, path: str | os.PathLike) -> None:
    """Write the rig as ``.npz`` (atomic)."""
    arrays = {k: np.asarray(getattr(rig, k)) for k in _ARRAYS}
    save_npz(
        path,
        **arrays,
        parents=np.asarray(rig.parents, dtype=np.int64),
        dof=np.asarray(rig.dof),
        ball_joints=np.asarray(rig.ball_joints, dtype=np.int64),
        hinge_joints=np.asarray(rig.hinge_joints, dtype=np.int64),
        hand_joints=np.asarray(rig.hand_joints, dtype=np.int64).reshape(2, -1),
        n_keypoints=np.int64(rig.n_keypoints),
        layout_json=np.asarray(rig.layout.to_json()),
        format_version=np.int64(FORMAT_VERSION),
    )


def load_rig(path: str | os.PathLike, dtype: jnp.dtype = jnp.float32) -> BodyRig:
    """Read a rig ``.npz``; a missing key or inconsistent shape raises :class:`InputError`."""
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise InputError(path, f"cannot read rig: {e}") from None
    need = set(_ARRAYS) | {
        "parents",
        "dof",
        "ball_joints",
        "hinge_joints",
        "hand_joints",
        "n_keypoints",
        "layout_json",
    }
    missing = sorted(need - set(z.files))
    if missing:
        raise InputError(path, f"rig file lacks keys {missing}")
    V, J = z["template"].shape[0], z["parents"].shape[0]
    checks = [
        (z["skin_indices"].shape[0] == V, "skin_indices rows != vertices"),
        (z["shape_basis"].shape[1:] == (V, 3), "shape_basis is not [S, V, 3]"),
        (z["rest_offsets"].shape == (J, 3), "rest_offsets is not [J, 3]"),
        (int(z["faces"].max(initial=0)) < V, "faces index past the vertices"),
        (int(z["kp_cols"].max(initial=0)) < V + J, "keypoint map column past [vertices; joints]"),
    ]
    for ok, problem in checks:
        if not ok:
            raise InputError(path, problem)
    rig = make_rig(
        parents=z["parents"],
        dof=z["dof"],
        ball_joints=z["ball_joints"],
        hinge_joints=z["hinge_joints"],
        hand_joints=z["hand_joints"],
        n_keypoints=int(z["n_keypoints"]),
        dtype=dtype,
        **{k: z[k] for k in _ARRAYS},
    )
    if rig.layout != ParamLayout.from_json(str(z["layout_json"])):
        raise InputError(path, "layout_json disagrees with the array sizes")
    return rig


def uv_sphere(n_rings: int, n_around: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed unit sphere: ``2 + n_rings·n_around`` vertices, ``2·n_rings·n_around`` outward faces."""
    th = np.pi * (np.arange(n_rings) + 1) / (n_rings + 1)
    ph = 2 * np.pi * np.arange(n_around) / n_around
    ring = np.stack(
        [
            np.sin(th)[:, None] * np.cos(ph),
            np.cos(th)[:, None] * np.ones_like(ph),
            np.sin(th)[:, None] * np.sin(ph),
        ],
        -1,
    ).reshape(-1, 3)
    verts = np.concatenate([[[0, 1, 0]], ring, [[0, -1, 0]]])
    return verts, ring_faces(n_rings, n_around)


def ring_faces(n_rings: int, n_around: int) -> Int[np.ndarray, "F 3"]:
    """Faces of a closed mesh whose vertices are a pole (0), ``n_rings`` rings of ``n_around``
    vertices, then a pole (last): a fan at each pole and a strip of quads (two triangles) between
    neighbouring rings, ``2·n_rings·n_around`` faces."""
    idx = 1 + np.arange(n_rings * n_around).reshape(n_rings, n_around)
    nxt = np.roll(idx, -1, axis=1)
    first = np.stack([np.zeros(n_around, int), nxt[0], idx[0]], -1)
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    mid = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    last = np.stack([np.full(n_around, n_rings * n_around + 1), idx[-1], nxt[-1]], -1)
    return np.concatenate([first, mid, last]).astype(np.int64)


def make_lod1_sized_rig(
    seed: int = 0,
    n_vertices_rings: tuple[int, int] = (103, 179),
    n_joints: int = 127,
    n_shape: int = 45,
    n_scale: int = 28,
    n_skin: int = 8,
) -> BodyRig:
    """A random but valid rig at MHR LOD1 sizes (18,439 V, 36,874 F, 127 J, 45 shape, 28 scale):
    an ellipsoidal closed mesh ~ 300 × 700 × 160 mm, a random joint tree inside it, nearest-joint
    skinning. For benchmarks of memory and speed, not for anatomy."""
    rng = np.random.default_rng(seed)
    v, f = uv_sphere(*n_vertices_rings)
    v = v * np.array([150.0, 350.0, 80.0])
    parents = np.array(
        [-1] + [int(rng.integers(0, max(j - 1, 1))) if j > 1 else 0 for j in range(1, n_joints)]
    )
    joints = rng.uniform(-1, 1, (n_joints, 3)) * np.array([100.0, 300.0, 50.0])
    joints[0] = 0
    offsets = joints - np.where(parents[:, None] >= 0, joints[np.maximum(parents, 0)], 0)
    d = np.linalg.norm(v[:, None] - joints[None], axis=-1)
    idx = np.argsort(d, axis=1)[:, :n_skin]
    w = np.exp(-np.take_along_axis(d, idx, 1) / 30.0)
    w /= w.sum(1, keepdims=True)
    dof = ["root"] + ["ball" if rng.random() < 0.6 else "hinge" for _ in range(n_joints - 1)]
    n_groups = 64
    vs = int(v.shape[0])
    kp_rows = np.repeat(np.arange(308), 3)
    kp_cols = rng.integers(0, vs, 308 * 3)
    hand = [list(range(n_joints - 30, n_joints - 15)), list(range(n_joints - 15, n_joints))]
    for j in hand[0] + hand[1]:
        dof[j] = "hand"
    axes = rng.normal(size=(n_joints, 3))
    return make_rig(
        parents=parents,
        dof=dof,
        hand_joints=hand,
        template=v,
        faces=f,
        rest_offsets=offsets,
        skin_indices=idx,
        skin_weights=w,
        shape_basis=rng.normal(size=(n_shape, vs, 3)) * 2.0,
        expression_basis=np.zeros((6, vs, 3)),
        scale_mean=np.zeros(n_groups),
        scale_basis=rng.normal(size=(n_scale, n_groups)) * 0.05,
        joint_scale_group=rng.integers(0, n_groups, n_joints),
        vertex_scale_group=rng.integers(0, n_groups, vs),
        hand_mean=np.zeros((2, 15)),
        hand_basis=rng.normal(size=(2, 6, 15)) * 0.3,
        kp_rows=kp_rows,
        kp_cols=kp_cols,
        kp_weights=np.full(308 * 3, 1 / 3),
        hinge_axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
    )
