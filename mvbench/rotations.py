"""Rotations, defined once for every backend: numpy (float64) and JAX (differentiable, jit-able).

Each function takes ``xp`` (``numpy`` or ``jax.numpy``); left as ``None`` it follows the input:
a JAX array (or tracer) gives ``jax.numpy``, anything else ``numpy`` (float64). Only arithmetic,
``where`` and ``stack`` are used, so the same code is what the camera model, the bundle
adjustment and the trainer run, and gradients are finite everywhere, including at zero angle and
at a zero (sin, cos) or 6D input.

Conventions: a rotation vector (axis-angle, OpenCV's "Rodrigues vector") ``r = θ k`` rotates by
``θ`` radians about the unit axis ``k`` (right-handed); matrices act on column vectors
(``x' = R @ x``). The 6D representation is the first two columns ``concat(R[:, 0], R[:, 1])``,
decoded by Gram–Schmidt. Quaternions are ``(x, y, z, w)``, scalar last (scipy's order).

Example:
    >>> R = rotvec_to_matrix(np.array([0.0, 0.0, np.pi / 2]))   # 90° about z
    >>> np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    True
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import jax
    from jaxtyping import Float

    Array = np.ndarray | jax.Array

#: below this squared angle (rad²) the Taylor series replaces sin θ / θ and (1 − cos θ) / θ²
_SMALL_THETA2 = 1e-8
_EPS = 1e-8


def array_namespace(*arrays: Any) -> ModuleType:
    """``jax.numpy`` if any argument is a JAX array or tracer, else ``numpy``.

    JAX is not imported here: if nothing imported it yet, no argument can be a JAX array.
    """
    jax = sys.modules.get("jax")
    if jax is not None and any(isinstance(a, jax.Array) for a in arrays):
        return jax.numpy
    return np


def _prepare(x: Any, xp: ModuleType | None) -> tuple[Any, ModuleType]:
    xp = array_namespace(x) if xp is None else xp
    return (np.asarray(x, dtype=np.float64) if xp is np else xp.asarray(x)), xp


def skew(v: Float[Array, "*batch 3"], xp: ModuleType | None = None) -> Float[Array, "*batch 3 3"]:
    """The cross-product matrix ``[v]×`` (``[v]× @ u == v × u``)."""
    v, xp = _prepare(v, xp)
    z = xp.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return xp.stack([xp.stack([z, -w, y], -1), xp.stack([w, z, -x], -1), xp.stack([-y, x, z], -1)], -2)


def rotvec_to_matrix(
    rvec: Float[Array, "*batch 3"], xp: ModuleType | None = None
) -> Float[Array, "*batch 3 3"]:
    """Rotation vectors → rotation matrices (Rodrigues: ``R = I + a [r]× + b [r]×²``).

    ``a = sin θ / θ`` and ``b = (1 − cos θ) / θ² = 2 sin²(θ/2) / θ²`` (no cancellation at small
    θ) switch to their Taylor series below θ = 1e-4, where both are exact in float64; the angle's
    square root is taken on a value kept away from zero, so values and gradients are finite at
    ``r = 0`` (there ``R = I`` and ``dR/dr = [·]×``). Agrees with ``cv2.Rodrigues`` to ~1e-15.
    """
    r, xp = _prepare(rvec, xp)
    th2 = xp.sum(r * r, axis=-1)
    small = th2 < _SMALL_THETA2
    th = xp.sqrt(xp.where(small, 1.0, th2))
    half = xp.sin(0.5 * th) / th
    a = xp.where(small, 1.0 - th2 / 6.0, xp.sin(th) / th)
    b = xp.where(small, 0.5 - th2 / 24.0, 2.0 * half * half)
    K = skew(r, xp)
    eye = xp.eye(3, dtype=K.dtype)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_rotvec(R: Float[Array, "*batch 3 3"], xp: ModuleType | None = None) -> Float[Array, "*batch 3"]:
    """Rotation matrices → rotation vectors with ``θ ∈ [0, π]`` (scipy's / ``jax.scipy``'s
    ``Rotation.as_rotvec``, robust near π; not differentiated anywhere in this project)."""
    R, xp = _prepare(R, xp)
    if xp is np:
        from scipy.spatial.transform import Rotation
    else:
        from jax.scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def _normalize(v: Any, xp: ModuleType) -> Any:
    n2 = xp.sum(v * v, axis=-1, keepdims=True)
    return v / xp.sqrt(xp.maximum(n2, _EPS))  # safe at zero: no NaN value or gradient


def rot6d_to_matrix(x: Float[Array, "*batch 6"], xp: ModuleType | None = None) -> Float[Array, "*batch 3 3"]:
    """6D → rotation by Gram–Schmidt (columns ``b1, b2, b1 × b2``); finite gradient at zero input."""
    x, xp = _prepare(x, xp)
    a1, a2 = x[..., :3], x[..., 3:6]
    b1 = _normalize(a1, xp)
    b2 = _normalize(a2 - xp.sum(b1 * a2, axis=-1, keepdims=True) * b1, xp)
    b3 = xp.cross(b1, b2)
    return xp.stack([b1, b2, b3], axis=-1)


def matrix_to_rot6d(R: Float[Array, "*batch 3 3"], xp: ModuleType | None = None) -> Float[Array, "*batch 6"]:
    """Rotation → 6D (its first two columns)."""
    R, xp = _prepare(R, xp)
    return xp.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def angle_to_sincos(angle: Float[Array, "*batch"], xp: ModuleType | None = None) -> Float[Array, "*batch 2"]:
    """Radians → ``(sin, cos)``."""
    a, xp = _prepare(angle, xp)
    return xp.stack([xp.sin(a), xp.cos(a)], axis=-1)


def sincos_to_matrix(
    sc: Float[Array, "*batch 2"], axis: Float[Array, "*batch 3"], xp: ModuleType | None = None
) -> Float[Array, "*batch 3 3"]:
    """Rotation about unit ``axis`` by the angle whose (sin, cos) is ``sc``.

    ``sc`` is normalised first (safe at zero), so no ``atan2`` is needed: ``R = I + s K + (1 − c) K²``.
    """
    xp = array_namespace(sc, axis) if xp is None else xp
    sc, _ = _prepare(sc, xp)
    sc = _normalize(sc, xp)
    Kx = skew(axis, xp)
    s, c = sc[..., 0, None, None], sc[..., 1, None, None]
    return xp.eye(3, dtype=Kx.dtype) + s * Kx + (1 - c) * (Kx @ Kx)


def angle_axis_to_matrix(
    angle: Float[Array, "*batch"], axis: Float[Array, "*batch 3"], xp: ModuleType | None = None
) -> Float[Array, "*batch 3 3"]:
    """Rotation by ``angle`` radians about unit ``axis``."""
    xp = array_namespace(angle, axis) if xp is None else xp
    return sincos_to_matrix(angle_to_sincos(angle, xp), axis, xp)


def quat_to_matrix(q: Float[Array, "*batch 4"], xp: ModuleType | None = None) -> Float[Array, "*batch 3 3"]:
    """Quaternions ``(x, y, z, w)`` (normalised here; safe at zero) → rotation matrices."""
    q, xp = _prepare(q, xp)
    q = q / xp.sqrt(xp.maximum(xp.sum(q * q, -1, keepdims=True), 1e-30))
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        xp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        xp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ]
    return xp.stack(rows, -2)


def euler_xyz_to_matrix(
    e: Float[Array, "*batch 3"], xp: ModuleType | None = None
) -> Float[Array, "*batch 3 3"]:
    """Angles ``(rx, ry, rz)`` → ``Rz(rz) @ Ry(ry) @ Rx(rx)`` (scipy's extrinsic ``"xyz"``; MHR's Euler)."""
    e, xp = _prepare(e, xp)
    c, s = xp.cos(e), xp.sin(e)
    cx, cy, cz, sx, sy, sz = c[..., 0], c[..., 1], c[..., 2], s[..., 0], s[..., 1], s[..., 2]
    rows = [
        xp.stack([cy * cz, -cx * sz + sx * sy * cz, sx * sz + cx * sy * cz], -1),
        xp.stack([cy * sz, cx * cz + sx * sy * sz, -sx * cz + cx * sy * sz], -1),
        xp.stack([-sy, sx * cy, cx * cy], -1),
    ]
    return xp.stack(rows, -2)


def safe_atan2(
    y: Float[Array, "*batch"], x: Float[Array, "*batch"], xp: ModuleType | None = None
) -> Float[Array, "*batch"]:
    """``atan2(y, x)``, 0 at the origin with a zero (not NaN) gradient there."""
    xp = array_namespace(y, x) if xp is None else xp
    ok = (x * x + y * y) > 0
    return xp.where(ok, xp.arctan2(y, xp.where(ok, x, 1.0)), 0.0)


def matrix_to_euler_zyx(
    R: Float[Array, "*batch 3 3"], xp: ModuleType | None = None
) -> Float[Array, "*batch 3"]:
    """Intrinsic ZYX Euler angles ``(θz, θy, θx)`` of ``R = Rz Ry Rx`` (``θy ∈ [−π/2, π/2]``).

    ``θx = atan2(R21, R22)``, ``θy = atan2(−R20, √(R00² + R10²))``, and ``θz`` from
    ``R Rx(θx)ᵀ = Rz Ry``, whose entries (0, 1) and (1, 1) are ``(−sin θz, cos θz)`` whatever ``θy``:
    ``θz = atan2(sin θx R02 − cos θx R01, cos θx R11 − sin θx R12)``. ``θz`` thus absorbs whatever
    ``θx`` the nearly vanishing ``R21, R22`` give near gimbal lock, and the angles reproduce ``R`` to
    rounding there too. At exact lock (``cos θy = 0``: ``R00 = R10 = R21 = R22 = 0``), where only
    ``θz ∓ θx`` is defined, ``θx = 0`` (``safe_atan2(0, 0)``) and ``θz = atan2(−R01, R11)``: the
    third angle set to 0, as scipy's ``as_euler`` and roma's ``rotmat_to_euler`` do. Gradients are
    finite everywhere, the lock included.
    """
    R, xp = _prepare(R, xp)
    tx = safe_atan2(R[..., 2, 1], R[..., 2, 2], xp)
    sx, cx = xp.sin(tx), xp.cos(tx)
    cy = xp.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2 + 1e-30)
    tz = safe_atan2(sx * R[..., 0, 2] - cx * R[..., 0, 1], cx * R[..., 1, 1] - sx * R[..., 1, 2], xp)
    return xp.stack([tz, safe_atan2(-R[..., 2, 0], cy, xp), tx], -1)
