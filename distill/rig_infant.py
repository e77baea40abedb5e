"""Procedural infant (and adult-proportioned) rig on :mod:`mvbench.skeleton`.

The mesh is a union of closed primitives around the bones — elliptical capsules per bone, an
ellipsoid head, palms and feet — a few thousand vertices. Skin weights are rigid to the bone's
parent joint with a linear blend into the child joint near it. The 308 keypoints are extra
vertices (not used by any face), rigidly skinned to the keypoint's joint with the keypoint's own
scale group and carrying the skeleton's expression basis, so that :func:`distill.body.forward`
reproduces ``mvbench.skeleton`` keypoints exactly. Identity shape: smooth random displacement
fields along the normals (zero on keypoint vertices).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from distill.body import BodyRig, make_rig, ring_faces, uv_sphere
from mvbench import skeleton as sk

# bone (child joint name) → (radius across x, radius across z) in mm; bones not listed get no mesh.
_BONE_RADII = {"spine": (60, 42), "chest": (62, 42), "neck": (48, 36), "head": (24, 24)}
for _s in ("left", "right"):
    _BONE_RADII |= {
        f"{_s}_shoulder": (22, 22),
        f"{_s}_elbow": (21, 21),
        f"{_s}_wrist": (17, 17),
        f"{_s}_hip": (38, 36),
        f"{_s}_knee": (30, 30),
        f"{_s}_ankle": (22, 22),
    }
    for _f in ("thumb", "forefinger", "middle_finger", "ring_finger", "pinky_finger"):
        _BONE_RADII |= {f"{_s}_{_f}_pip": (4.5, 4.5), f"{_s}_{_f}_dip": (4.0, 4.0)}

_HEAD_AXES = np.array([53.0, 63.0, 58.0])  # just inside the skeleton's face ellipsoid (55, 65, 60)


def _perp_frame(d):
    e1 = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 0, 1.0])
    e1 = e1 - (e1 @ d) * d
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def _capsule(a, b, rx, rz, spacing_mm):
    """Closed elliptical capsule from ``a`` to ``b``: (vertices, faces, t = position along the bone / length)."""
    d = b - a
    length = np.linalg.norm(d)
    d = d / length
    e1, e2 = _perp_frame(d)
    r = max(rx, rz)
    n_around = max(8, int(np.ceil(2 * np.pi * r / spacing_mm)))
    n_cap = max(2, int(np.ceil(0.5 * np.pi * r / spacing_mm)))
    n_cyl = max(2, int(np.ceil(length / spacing_mm)) + 1)
    phi = np.linspace(-0.5 * np.pi, 0, n_cap + 1)[1:]  # cap at a, pole excluded
    along = np.concatenate(
        [np.sin(phi) * r, np.linspace(0, length, n_cyl)[1:-1], length + np.sin(-phi[::-1]) * r]
    )
    rad = np.concatenate([np.cos(phi), np.ones(n_cyl - 2), np.cos(phi[::-1])])
    ang = 2 * np.pi * np.arange(n_around) / n_around
    ring = (
        rad[:, None, None] * (np.cos(ang)[:, None] * rx * e1 + np.sin(ang)[:, None] * rz * e2)
        + along[:, None, None] * d
        + a
    )
    pts = np.concatenate([[a - r * d], ring.reshape(-1, 3), [b + r * d]])
    t = np.concatenate([[-r], np.repeat(along, n_around), [length + r]]) / length
    f = ring_faces(len(along), n_around)
    # orient outward
    c = pts[f].mean(1)
    n = np.cross(pts[f[:, 1]] - pts[f[:, 0]], pts[f[:, 2]] - pts[f[:, 0]])
    axis_pt = a + np.clip(((c - a) @ d), 0, length)[:, None] * d
    flip = (n * (c - axis_pt)).sum(1) < 0
    f[flip] = f[flip][:, ::-1]
    return pts, f, t


def _ellipsoid(centre, axes, spacing_mm):
    n = max(8, int(np.ceil(np.pi * axes.max() / spacing_mm)))
    v, f = uv_sphere(n, 2 * n)
    return centre + v * axes, f


@functools.lru_cache(maxsize=None)
def _infant_mesh(spacing_mm: float):
    """(vertices, faces, skin_idx [V,2], skin_w [V,2], vertex_scale_group [V]) of the infant mesh."""
    J_rest = sk.forward_kinematics(
        np.broadcast_to(np.eye(3), (sk.N_JOINTS, 3, 3)), np.eye(3), np.zeros(3), sk.INFANT_OFFSETS
    )[0]
    V, F, I, W, G = [], [], [], [], []
    n = 0

    def add(v, f, idx, w, g):
        nonlocal n
        V.append(v), F.append(f + n), I.append(idx), W.append(w), G.append(np.full(len(v), g))
        n += len(v)

    for child, (rx, rz) in _BONE_RADII.items():
        c = sk.JOINT_INDEX[child]
        p = sk.PARENTS[c]
        pv, f, t = _capsule(J_rest[p], J_rest[c], rx, rz, spacing_mm)
        add(
            pv,
            f,
            np.stack([np.full(len(pv), p), np.full(len(pv), c)], -1),
            _blend(t),
            sk.JOINT_SCALE_GROUP[c],
        )
        if child.endswith("_dip"):  # the distal phalanx, rigid to the dip joint
            pv, f, _ = _capsule(J_rest[c], J_rest[c] + np.array([0, -7.0, 0]), rx, rz, spacing_mm)
            add(
                pv,
                f,
                np.stack([np.full(len(pv), c)] * 2, -1),
                np.tile([1.0, 0.0], (len(pv), 1)),
                sk._G["hand"],
            )
    head = sk.JOINT_INDEX["head"]
    hv, hf = _ellipsoid(J_rest[head], _HEAD_AXES, spacing_mm)
    add(hv, hf, np.stack([np.full(len(hv), head)] * 2, -1), np.tile([1.0, 0.0], (len(hv), 1)), sk._G["head"])
    for side, s in (("left", 1), ("right", -1)):
        ank, wr = sk.JOINT_INDEX[f"{side}_ankle"], sk.JOINT_INDEX[f"{side}_wrist"]
        fv, ff = _ellipsoid(
            J_rest[ank] + np.array([s * 4, -22, 18]), np.array([20.0, 11.0, 40.0]), spacing_mm
        )
        add(
            fv,
            ff,
            np.stack([np.full(len(fv), ank)] * 2, -1),
            np.tile([1.0, 0.0], (len(fv), 1)),
            sk._G["foot"],
        )
        pv, pf = _ellipsoid(J_rest[wr] + np.array([0, -20, 2]), np.array([7.0, 17.0, 15.0]), spacing_mm)
        add(
            pv, pf, np.stack([np.full(len(pv), wr)] * 2, -1), np.tile([1.0, 0.0], (len(pv), 1)), sk._G["hand"]
        )
    return (
        np.concatenate(V),
        np.concatenate(F),
        np.concatenate(I).astype(np.int64),
        np.concatenate(W),
        np.concatenate(G).astype(np.int64),
    )


def _blend(t):
    """Weights (parent, child) along a bone: rigid to the parent, blending over t ∈ [0.75, 1.25]."""
    wc = np.clip((t - 0.75) / 0.5, 0, 1)
    wc = wc * wc * (3 - 2 * wc)
    return np.stack([1 - wc, wc], -1)


def _hand_basis(n_hand: int) -> np.ndarray:
    """``[n_hand, 15]`` finger synergies: per-finger curl (thumb … pinky), knuckle flex, distal flex."""
    rows = [np.kron(np.eye(5)[f], np.ones(3)) for f in range(5)]
    rows += [np.tile([1.0, 0, 0], 5), np.tile([0, 0, 1.0], 5), np.tile([0, 1.0, 0], 5)]
    if n_hand > len(rows):
        raise ValueError(f"n_hand ≤ {len(rows)}")
    return np.stack(rows[:n_hand])


def _rig(log_scale_mean, n_shape, n_hand, seed, spacing_mm, dtype) -> BodyRig:
    verts, faces, sidx, sw, vgroup = _infant_mesh(spacing_mm)
    nm = len(verts)
    # keypoint vertices
    kj, koff, kg = sk.keypoint_definition()
    J_rest = sk.forward_kinematics(
        np.broadcast_to(np.eye(3), (sk.N_JOINTS, 3, 3)), np.eye(3), np.zeros(3), sk.INFANT_OFFSETS
    )[0]
    kv = J_rest[kj] + koff
    verts_all = np.concatenate([verts, kv])
    sidx = np.concatenate([sidx, np.stack([kj, kj], -1)])
    sw = np.concatenate([sw, np.tile([1.0, 0.0], (308, 1))])
    vgroup = np.concatenate([vgroup, kg])
    V = len(verts_all)
    expr = np.zeros((sk.N_EXPRESSION, V, 3))
    expr[:, nm + 70 :] = sk.expression_basis()
    # identity shape: smooth random fields along the rest normals, ~3 mm std per unit coefficient
    rng = np.random.default_rng(seed)
    normals = _vertex_normals_np(verts, faces)
    centres = verts[rng.integers(0, nm, (n_shape, 12))]
    amp = rng.normal(size=(n_shape, 12))
    d2 = ((verts[None, None] - centres[:, :, None]) ** 2).sum(-1)
    field = (amp[:, :, None] * np.exp(-d2 / (2 * 80.0**2))).sum(1)
    field *= 3.0 / np.maximum(field.std(axis=1, keepdims=True), 1e-9)
    shape = np.zeros((n_shape, V, 3))
    shape[:, :nm] = field[:, :, None] * normals[None]
    hb = _hand_basis(n_hand)
    hands = [
        [
            sk.JOINT_INDEX[f"{side}_{f}_{p}"]
            for f in ("thumb", "forefinger", "middle_finger", "ring_finger", "pinky_finger")
            for p in ("mcp", "pip", "dip")
        ]
        for side in ("left", "right")
    ]
    dof = ["hand" if j in set(hands[0] + hands[1]) else d for j, d in enumerate(sk.DOF)]
    return make_rig(
        parents=sk.PARENTS,
        dof=dof,
        ball_joints=sk.BALL_JOINTS,
        hinge_joints=sk.BODY_HINGES,
        hand_joints=hands,
        template=verts_all,
        faces=faces,
        rest_offsets=sk.INFANT_OFFSETS,
        skin_indices=sidx,
        skin_weights=sw,
        shape_basis=shape,
        expression_basis=expr,
        scale_mean=log_scale_mean,
        scale_basis=np.eye(len(sk.SCALE_GROUPS)),
        joint_scale_group=sk.JOINT_SCALE_GROUP,
        vertex_scale_group=vgroup,
        hand_mean=np.zeros((2, 15)),
        hand_basis=np.stack([hb, hb]),
        kp_rows=np.arange(308),
        kp_cols=nm + np.arange(308),
        kp_weights=np.ones(308),
        hinge_axes=sk.HINGE_AXES,
        dtype=dtype,
    )


def _vertex_normals_np(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, f[:, k], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


def infant_rig(
    n_shape: int = 10, n_hand: int = 6, seed: int = 0, spacing_mm: float = 9.0, dtype: jnp.dtype = jnp.float32
) -> BodyRig:
    """The infant template rig (``scale_mean = 0``: the skeleton's infant offsets)."""
    return _rig(np.zeros(len(sk.SCALE_GROUPS)), n_shape, n_hand, seed, spacing_mm, dtype)


def adult_rig(
    n_shape: int = 10, n_hand: int = 6, seed: int = 0, spacing_mm: float = 9.0, dtype: jnp.dtype = jnp.float32
) -> BodyRig:
    """Same topology with adult proportions as the mean (``scale_mean = skeleton.ADULT_LOG_SCALE``)."""
    return _rig(np.asarray(sk.ADULT_LOG_SCALE, dtype=np.float64), n_shape, n_hand, seed, spacing_mm, dtype)
