"""The lens model, defined once: OpenCV's pinhole distortion (k1 k2 p1 p2 [k3 [k4 k5 k6]]) and
OpenCV's fisheye model (``cv2.fisheye``, k1 k2 k3 k4), projection and undistortion.

API
---
Pure core: scalar-style functions of coordinates and coefficients that use only ``+ − × /``,
comparisons and the math functions passed in, so the same source serves numpy arrays, JAX arrays
(traced, jit-ed, differentiated) and numba (``numba.njit(fn)`` compiles it as is; the
triangulation kernels do; numba takes ``math.sqrt``/``math.atan`` as arguments from compiled
code, not from Python). They call no other Python function (numba could not compile that).
``one`` is the number 1 in the arithmetic's type: numba promotes float32 to float64 on an
untyped literal, so float32 kernels pass ``numpy.float32(1)``. Polynomials are in Horner form
(the pre-lens ``mvbench.camera`` expanded the powers: results moved by ~1 ulp).

- ``distort_xy(x, y, k1, k2, p1, p2, k3, k4, k5, k6, rational=True, one=1.0) -> (xd, yd)``
- ``distort_fisheye_xy(x, y, k1, k2, k3, k4, sqrt, atan, one=1.0) -> (xd, yd)``
- ``fisheye_theta_d(theta, k1, k2, k3, k4, one=1.0) -> theta_d``
- ``undistort_fixed_point_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational=True,
  one=1.0) -> (x, y)``: one step of OpenCV's ``cv2.undistortPoints`` iteration.
- ``undistort_newton_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational=True, one=1.0)
  -> (x, y, step²)``: one Newton step on ``distort_xy(x, y) = (x0, y0)``.
- ``undistort_fisheye_newton_step(theta, theta_d, k1, k2, k3, k4, one=1.0) -> (theta, step)``
- ``to_pixels(xd, yd, fx, fy, cx, cy, skew) -> (u, v)``; ``from_pixels(u, v, fx, fy, cx, cy,
  skew) -> (xd, yd)``.

``rational=False`` drops k4 k5 k6 (a Python constant, so numba compiles the terms away). ``x0, y0``
are the distorted normalised coordinates; NaN in → NaN out everywhere.

Array API (``[..., 2]`` / ``[..., 3]`` arrays; ``xp`` = ``numpy`` or ``jax.numpy``):

- ``N_DIST = 8``; ``pad_dist(dist, xp=np) -> [..., 8]``
- ``distort_normalized(xy, dist, xp=np)``; ``distort_fisheye(xy, dist, xp=np)``
- ``project_camera_frame(points_cam, K, dist, xp=np, fisheye=False) -> [..., 2]`` pixels
- ``project_points(points_world, K, dist, R, t, xp=np) -> [..., 2]`` pixels (pinhole model)
- ``undistort_normalized(xyd, dist, max_iter=200, tol=1e-14)`` and
  ``undistort_fisheye(xyd, dist, n_iter=30)`` (numpy, iterated to convergence).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from jaxtyping import Float

N_DIST = 8  # k1 k2 p1 p2 k3 k4 k5 k6
NEWTON_MAX_ITER = 20
NEWTON_TOL = 1e-10  # |step| below this: the next error is ~1e-20 (quadratic convergence)

Array = Any  # a numpy or JAX array (or a numba scalar inside a kernel)


# ---- pure core ---------------------------------------------------------------------------------


def distort_xy(x, y, k1, k2, p1, p2, k3, k4, k5, k6, rational=True, one=1.0):
    """OpenCV's distortion of undistorted normalised coordinates ``(x, y)`` → ``(xd, yd)``."""
    two = one + one
    r2 = x * x + y * y
    num = one + r2 * (k1 + r2 * (k2 + r2 * k3))
    radial = (num / (one + r2 * (k4 + r2 * (k5 + r2 * k6)))) if rational else num
    xd = x * radial + two * p1 * x * y + p2 * (r2 + two * x * x)
    yd = y * radial + p1 * (r2 + two * y * y) + two * p2 * x * y
    return xd, yd


def fisheye_theta_d(theta, k1, k2, k3, k4, one=1.0):
    """``θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`` of OpenCV's fisheye model."""
    t2 = theta * theta
    return theta * (one + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def distort_fisheye_xy(x, y, k1, k2, k3, k4, sqrt, atan, one=1.0):
    """OpenCV's fisheye model: with ``r = |(x, y)|``, ``θ = atan r``, the point scaled by ``θd/r``
    (by 1 at ``r < 1e-12``, its limit). ``sqrt``, ``atan``: the backend's (``math.*`` in numba,
    ``np.*``, ``jnp.*``)."""
    r = sqrt(x * x + y * y)
    small = r < 1e-12
    safe = r + small * one  # comparisons as 0/1: no branch, so arrays and tracers take it too
    th = atan(safe)
    t2 = th * th  # fisheye_theta_d written out: numba cannot call a plain Python function
    scale = th * (one + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) / safe
    scale = scale + small * (one - scale)
    return x * scale, y * scale


def undistort_fixed_point_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational=True, one=1.0):
    """One step of OpenCV's fixed-point undistortion from the estimate ``(x, y)`` of the point that
    distorts to ``(x0, y0)``; the first step starts at ``(x, y) = (x0, y0)``."""
    two = one + one
    r2 = x * x + y * y
    den = one + r2 * (k1 + r2 * (k2 + r2 * k3))
    icd = ((one + r2 * (k4 + r2 * (k5 + r2 * k6))) / den) if rational else one / den
    return (
        (x0 - two * p1 * x * y - p2 * (r2 + two * x * x)) * icd,
        (y0 - p1 * (r2 + two * y * y) - two * p2 * x * y) * icd,
    )


def undistort_newton_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational=True, one=1.0):
    """One Newton step on ``distort_xy(x, y) = (x0, y0)`` with the analytic 2×2 Jacobian:
    ``(x, y, |step|²)``.

    The radial factor is ``num/D``; the residual, the Jacobian and its determinant are carried
    multiplied by ``D``, ``D²`` and ``D⁴`` so the step needs one division (``D`` is 1 for the usual
    5-term model and ≈ 1 otherwise, so nothing overflows)."""
    two = one + one
    three = two + one
    six = three + three
    r2 = x * x + y * y
    num = one + r2 * (k1 + r2 * (k2 + r2 * k3))
    D = (one + r2 * (k4 + r2 * (k5 + r2 * k6))) if rational else one
    D2 = D * D
    dradD2 = (k1 + r2 * (two * k2 + three * k3 * r2)) * D  # d rad/d r² · D²
    if rational:
        dradD2 = dradD2 - num * (k4 + r2 * (two * k5 + three * k6 * r2))
    fxD = x * num + (two * p1 * x * y + p2 * (r2 + two * x * x) - x0) * D
    fyD = y * num + (p1 * (r2 + two * y * y) + two * p2 * x * y - y0) * D
    aD2 = num * D + two * x * x * dradD2 + (two * p1 * y + six * p2 * x) * D2
    bD2 = two * x * y * dradD2 + (two * p1 * x + two * p2 * y) * D2
    cD2 = num * D + two * y * y * dradD2 + (six * p1 * y + two * p2 * x) * D2
    q = D / (aD2 * cD2 - bD2 * bD2)
    sx = (cD2 * fxD - bD2 * fyD) * q
    sy = (aD2 * fyD - bD2 * fxD) * q
    return x - sx, y - sy, sx * sx + sy * sy


def undistort_fisheye_newton_step(theta, theta_d, k1, k2, k3, k4, one=1.0):
    """One Newton step on ``fisheye_theta_d(θ) = θd``: ``(θ, step)``."""
    three = one + one + one
    five, seven, nine = three + one + one, three + three + one, three * three
    t2 = theta * theta
    f = theta * (one + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d  # fisheye_theta_d, written out
    df = one + t2 * (three * k1 + t2 * (five * k2 + t2 * (seven * k3 + t2 * nine * k4)))
    step = f / df
    return theta - step, step


def to_pixels(xd, yd, fx, fy, cx, cy, skew):
    """Distorted normalised coordinates → pixels (``K`` with skew)."""
    return fx * xd + skew * yd + cx, fy * yd + cy


def from_pixels(u, v, fx, fy, cx, cy, skew):
    """Pixels → distorted normalised coordinates (the inverse of :func:`to_pixels`)."""
    yd = (v - cy) / fy
    return (u - cx - skew * yd) / fx, yd


# ---- array API ---------------------------------------------------------------------------------


def pad_dist(dist: Float[Array, "*batch n"], xp: Any = np) -> Float[Array, "*batch 8"]:
    """Pad a distortion vector (4, 5 or 8 terms, leading dims allowed) to the 8-term model."""
    dist = xp.asarray(dist)
    n = dist.shape[-1]
    if n > N_DIST:
        raise ValueError(
            f"distortion has {n} terms; at most {N_DIST} (k1 k2 p1 p2 k3 k4 k5 k6) are supported"
        )
    if n == N_DIST:
        return dist
    return xp.concatenate([dist, xp.zeros(dist.shape[:-1] + (N_DIST - n,), dtype=dist.dtype)], axis=-1)


def distort_normalized(
    xy: Float[Array, "*batch 2"], dist: Float[Array, "*#batch 8"], xp: Any = np
) -> Float[Array, "*batch 2"]:
    """:func:`distort_xy` on ``[..., 2]`` normalised coordinates; ``dist`` ``[8]`` (or
    broadcastable ``[..., 8]``). NaN in → NaN out."""
    k = [dist[..., i] for i in range(N_DIST)]
    xd, yd = distort_xy(xy[..., 0], xy[..., 1], *k)
    return xp.stack([xd, yd], axis=-1)


def distort_fisheye(
    xy: Float[Array, "*batch 2"], dist: Float[Array, "*#batch 4"], xp: Any = np
) -> Float[Array, "*batch 2"]:
    """:func:`distort_fisheye_xy` on ``[..., 2]`` normalised coordinates; ``dist`` k1 k2 k3 k4."""
    k = [dist[..., i] for i in range(4)]
    xd, yd = distort_fisheye_xy(xy[..., 0], xy[..., 1], *k, xp.sqrt, xp.arctan)
    return xp.stack([xd, yd], axis=-1)


def project_camera_frame(
    points_cam: Float[Array, "*batch 3"],
    K: Float[Array, "3 3"],
    dist: Float[Array, " n"],
    xp: Any = np,
    fisheye: bool = False,
) -> Float[Array, "*batch 2"]:
    """Camera-frame points (mm) → distorted pixels (``fisheye``: ``dist`` is the 4-term
    ``cv2.fisheye`` model, else 4, 5 or 8 OpenCV terms). Points at or behind the camera plane go
    through the same formula (callers decide what that means)."""
    x = points_cam[..., 0] / points_cam[..., 2]
    y = points_cam[..., 1] / points_cam[..., 2]
    dist = xp.asarray(dist)
    if fisheye:
        xd, yd = distort_fisheye_xy(x, y, *(dist[..., i] for i in range(4)), xp.sqrt, xp.arctan)
    else:
        d = pad_dist(dist, xp=xp)
        xd, yd = distort_xy(x, y, *(d[..., i] for i in range(N_DIST)))
    u, v = to_pixels(xd, yd, K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
    return xp.stack([u, v], axis=-1)


def project_points(
    points_world: Float[Array, "*batch 3"],
    K: Float[Array, "3 3"],
    dist: Float[Array, " n"],
    R: Float[Array, "3 3"],
    t: Float[Array, "3"],
    xp: Any = np,
) -> Float[Array, "*batch 2"]:
    """World points (mm) → distorted pixels through one pinhole camera (``X_cam = R X + t``);
    pass ``xp=jax.numpy`` for a differentiable, jit-able projection."""
    points_cam = xp.einsum("ij,...j->...i", R, points_world) + t
    return project_camera_frame(points_cam, K, dist, xp=xp)


def undistort_normalized(
    xyd: Float[np.ndarray, "*batch 2"], dist: Float[np.ndarray, " n"], max_iter: int = 200, tol: float = 1e-14
) -> Float[np.ndarray, "*batch 2"]:
    """Invert :func:`distort_normalized` to convergence (numpy).

    OpenCV's default 5 iterations leave ~0.1 px at k1 ≈ −0.25 near the corners. Here:
    two of OpenCV's fixed-point steps, then Newton steps until every point's step is < 1e-10
    (quadratic convergence: the error left is at rounding level, the root OpenCV's iteration
    converges to); points where Newton has not converged after 20 steps (or left the finite
    range) fall back to the fixed-point iteration run until the largest update is below ``tol``
    or ``max_iter`` is reached. NaN stays NaN.
    """
    d = [float(v) for v in pad_dist(np.asarray(dist, dtype=np.float64))]
    xyd = np.asarray(xyd, dtype=np.float64)
    shape = xyd.shape
    x0 = xyd[..., 0].reshape(-1)
    y0 = xyd[..., 1].reshape(-1)
    if not any(d):
        return np.stack([x0, y0], axis=-1).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x, y = undistort_fixed_point_step(x0, y0, x0, y0, *d)
        x, y = undistort_fixed_point_step(x, y, x0, y0, *d)
        live = np.isfinite(x0) & np.isfinite(y0)
        for _ in range(NEWTON_MAX_ITER):
            if not live.any():
                break
            xn, yn, step2 = undistort_newton_step(x[live], y[live], x0[live], y0[live], *d)
            x[live], y[live] = xn, yn
            live[live] = ~(step2 < NEWTON_TOL * NEWTON_TOL)  # NaN steps stay live and end in the fallback
        if live.any():
            x[live], y[live] = _fixed_point_to_convergence(x0[live], y0[live], d, max_iter, tol)
    return np.stack([x, y], axis=-1).reshape(shape)


def _fixed_point_to_convergence(x0, y0, d, max_iter, tol):
    """OpenCV's fixed-point iteration run until the largest update is < ``tol``."""
    x, y = x0.copy(), y0.copy()
    finite = np.isfinite(x) & np.isfinite(y)
    for _ in range(max_iter):
        xn, yn = undistort_fixed_point_step(x, y, x0, y0, *d)
        step = max(
            np.max(np.abs(np.where(finite, xn - x, 0.0)), initial=0.0),
            np.max(np.abs(np.where(finite, yn - y, 0.0)), initial=0.0),
        )
        x, y = xn, yn
        if step < tol:
            break
    return x, y


def undistort_fisheye(
    xyd: Float[np.ndarray, "*batch 2"], dist: Float[np.ndarray, "4"], n_iter: int = 30
) -> Float[np.ndarray, "*batch 2"]:
    """Invert :func:`distort_fisheye` (numpy): Newton on θ from ``θd = |xyd|`` to convergence.
    NaN stays NaN, and so does a point whose θd is beyond the model's monotonic range (no θ in
    [0, π/2) maps to it)."""
    k1, k2, k3, k4 = (float(v) for v in np.asarray(dist, np.float64).reshape(-1)[:4])
    xyd = np.asarray(xyd, np.float64)
    thd = np.sqrt(xyd[..., 0] ** 2 + xyd[..., 1] ** 2)
    th = np.minimum(thd, 1.5)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(n_iter):
            th, step = undistort_fisheye_newton_step(th, thd, k1, k2, k3, k4)
            if np.nanmax(np.abs(step), initial=0.0) < 1e-15:
                break
        bad = (th < 0) | (th >= np.pi / 2) | (np.abs(fisheye_theta_d(th, k1, k2, k3, k4) - thd) > 1e-9)
        scale = np.where(thd > 1e-15, np.tan(th) / np.where(thd > 1e-15, thd, 1.0), 1.0)
    scale = np.where(bad | np.isnan(thd), np.nan, scale)
    return xyd * scale[..., None]
