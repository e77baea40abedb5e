"""mvbench.rotations: one definition for numpy and JAX, checked against OpenCV and scipy, with
finite gradients at zero angle."""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mvbench import rotations as rot


def _rotvecs(rng, n=50):
    """Random directions at angles from 1e-10 rad (the series branch) to just below π."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    theta = np.concatenate(
        [[0.0, 1e-10, 1e-6, 9.9e-5, 1.01e-4, 1e-3], rng.uniform(0, np.pi - 1e-3, n - 7), [np.pi - 1e-6]]
    )
    return axis * theta[:, None]


def test_rotvec_to_matrix_matches_opencv_and_inverts():
    rv = _rotvecs(np.random.default_rng(0))
    R = rot.rotvec_to_matrix(rv)
    assert isinstance(R, np.ndarray) and R.dtype == np.float64 and R.shape == (50, 3, 3)
    ref = np.stack([cv2.Rodrigues(r)[0] for r in rv])
    np.testing.assert_allclose(R, ref, atol=2e-15, rtol=0)
    np.testing.assert_allclose(rot.matrix_to_rotvec(R), rv, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(rot.rotvec_to_matrix(np.zeros(3)), np.eye(3))
    assert rot.rotvec_to_matrix(rv.reshape(5, 10, 3)).shape == (5, 10, 3, 3)
    assert rot.rotvec_to_matrix([0.1, 0.2, 0.3]).shape == (3, 3)  # lists are accepted


def test_jax_follows_the_input_and_agrees_with_numpy():
    rv = _rotvecs(np.random.default_rng(1))
    Rj = jax.jit(rot.rotvec_to_matrix)(jnp.asarray(rv, jnp.float32))
    assert isinstance(Rj, jax.Array) and Rj.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(Rj), rot.rotvec_to_matrix(rv), atol=1e-6)
    np.testing.assert_allclose(np.asarray(rot.matrix_to_rotvec(Rj)), rv, atol=5e-3)  # float32 near π
    assert rot.array_namespace(np.zeros(3)) is np and rot.array_namespace(np.zeros(3), jnp.zeros(3)) is jnp


def test_rotvec_gradient_is_finite_and_exact_at_zero_and_continuous_at_the_switch():
    jac = jax.jacfwd(rot.rotvec_to_matrix)
    J0 = np.asarray(jac(jnp.zeros(3)))  # [3, 3, 3]: dR/dr_i = [e_i]x at r = 0
    np.testing.assert_allclose(np.moveaxis(J0, -1, 0), rot.skew(np.eye(3)), atol=1e-7)
    g = jax.grad(lambda r: (rot.rotvec_to_matrix(r) @ jnp.array([1.0, 2.0, 3.0])).sum())(jnp.zeros(3))
    assert bool(jnp.all(jnp.isfinite(g)))
    with jax.enable_x64(True):
        # on both sides of the series switch (θ = 1e-4) and far from it, the Jacobian is the
        # derivative of the values (central differences)
        axis = np.array([0.6, -0.8, 0.0])
        h = 1e-7
        for r in (axis * 0.99e-4, axis * 1.01e-4, np.array([0.3, -0.2, 0.9])):
            fd = np.stack(
                [
                    (rot.rotvec_to_matrix(r + h * e) - rot.rotvec_to_matrix(r - h * e)) / (2 * h)
                    for e in np.eye(3)
                ],
                -1,
            )
            np.testing.assert_allclose(np.asarray(jac(jnp.asarray(r))), fd, atol=1e-8)


def test_rot6d_round_trip_and_gradient_at_zero():
    R = rot.rotvec_to_matrix(_rotvecs(np.random.default_rng(2)))
    np.testing.assert_allclose(rot.rot6d_to_matrix(rot.matrix_to_rot6d(R)), R, atol=1e-12)
    noisy = 3.0 * rot.matrix_to_rot6d(R) + np.random.default_rng(3).normal(0, 0.01, (50, 6))
    Rn = rot.rot6d_to_matrix(noisy)
    np.testing.assert_allclose(Rn @ np.swapaxes(Rn, -1, -2), np.broadcast_to(np.eye(3), Rn.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(Rn), 1.0, atol=1e-12)
    g = jax.grad(lambda x: rot.rot6d_to_matrix(x).sum())(jnp.zeros(6))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_sincos_and_angle_axis_agree_with_rotvec_and_are_safe_at_zero():
    rng = np.random.default_rng(4)
    a = rng.uniform(-3, 3, 20)
    axis = rng.normal(size=(20, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    expect = rot.rotvec_to_matrix(axis * a[:, None])
    np.testing.assert_allclose(rot.sincos_to_matrix(5.0 * rot.angle_to_sincos(a), axis), expect, atol=1e-12)
    np.testing.assert_allclose(rot.angle_axis_to_matrix(a, axis), expect, atol=1e-12)
    g = jax.grad(lambda sc: rot.sincos_to_matrix(sc, jnp.asarray(axis[0])).sum())(jnp.zeros(2))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_quaternion_and_euler_conventions_match_scipy():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(30, 4))
    np.testing.assert_allclose(rot.quat_to_matrix(4.0 * q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    e = rng.uniform(-np.pi, np.pi, (30, 3))
    np.testing.assert_allclose(
        rot.euler_xyz_to_matrix(e), Rotation.from_euler("xyz", e).as_matrix(), atol=1e-12
    )
    R = Rotation.from_euler("ZYX", rng.uniform(-1.5, 1.5, (30, 3))).as_matrix()
    np.testing.assert_allclose(
        rot.matrix_to_euler_zyx(R), Rotation.from_matrix(R).as_euler("ZYX"), atol=1e-10
    )
    assert rot.safe_atan2(np.array(0.0), np.array(0.0)) == 0.0
    g = jax.grad(lambda v: rot.safe_atan2(v[0], v[1]))(jnp.zeros(2))
    assert bool(jnp.all(g == 0))


@pytest.mark.parametrize(
    "fn, shape",
    [
        (rot.rotvec_to_matrix, (3,)),
        (rot.rot6d_to_matrix, (6,)),
        (rot.quat_to_matrix, (4,)),
        (rot.euler_xyz_to_matrix, (3,)),
    ],
)
def test_numpy_and_jax_give_the_same_numbers(fn, shape):
    x = np.random.default_rng(6).normal(size=(8,) + shape)
    with jax.enable_x64(True):
        np.testing.assert_allclose(np.asarray(fn(jnp.asarray(x))), fn(x), atol=1e-14, rtol=0)


def _locked(theta_z, theta_x, sign):
    """``Rz(θz) Ry(±π/2) Rx(θx)`` in closed form, with its zeros exact: at ``θy = π/2`` the matrix
    depends on ``θx − θz`` only, at ``θy = −π/2`` on ``θx + θz``."""
    a = theta_x - theta_z if sign > 0 else theta_x + theta_z
    s, c = np.sin(a), np.cos(a)
    z = np.zeros_like(a)
    if sign > 0:
        rows = [[z, s, c], [z, c, -s], [z - 1, z, z]]
    else:
        rows = [[z, -s, -c], [z, c, -s], [z + 1, z, z]]
    return np.stack([np.stack(r, -1) for r in rows], -2)


@pytest.mark.parametrize("sign", [1, -1])
def test_matrix_to_euler_zyx_at_exact_gimbal_lock(sign):
    """θy = ±π/2 with R00 = R10 = R21 = R22 = 0 exactly: the third angle is 0 and θz carries θz ∓ θx
    (scipy's choice), in numpy and in JAX (float32 and float64), with finite gradients."""
    rng = np.random.default_rng(7)
    tz, tx = rng.uniform(-np.pi, np.pi, 16), rng.uniform(-np.pi, np.pi, 16)
    R = _locked(tz, tx, sign)
    np.testing.assert_allclose(
        R, rot.euler_xyz_to_matrix(np.stack([tx, np.full(16, sign * np.pi / 2), tz], -1)), atol=1e-15
    )
    closed = np.stack(
        [np.angle(np.exp(1j * (tz - sign * tx))), np.full(16, sign * np.pi / 2), np.zeros(16)], -1
    )
    e = rot.matrix_to_euler_zyx(R)
    np.testing.assert_allclose(e, closed, atol=1e-12)
    with pytest.warns(UserWarning, match="Gimbal lock"):
        np.testing.assert_allclose(e, Rotation.from_matrix(R).as_euler("ZYX"), atol=1e-12)
    np.testing.assert_allclose(rot.euler_xyz_to_matrix(e[:, ::-1]), R, atol=1e-15)
    for dtype, tol in ((jnp.float32, 1e-6), (jnp.float64, 1e-14)):
        with jax.enable_x64(dtype == jnp.float64):
            Rj = jnp.asarray(R, dtype)
            ej = jax.jit(rot.matrix_to_euler_zyx)(Rj)
            assert ej.dtype == dtype
            np.testing.assert_allclose(np.asarray(rot.euler_xyz_to_matrix(ej[:, ::-1])), R, atol=tol)
            np.testing.assert_allclose(np.asarray(ej[:, 1:]), closed[:, 1:], atol=tol)
            g = jax.grad(lambda r: jnp.sum(rot.matrix_to_euler_zyx(r) * jnp.array([1.0, 2.0, 3.0], dtype)))(
                Rj
            )
            assert bool(jnp.all(jnp.isfinite(g)))


def test_matrix_to_euler_zyx_reproduces_the_matrix_near_gimbal_lock():
    """θy within 1e-12…1e-2 of ±π/2, matrices with relative (6D decode) and absolute (products)
    rounding: the angles rebuild R to rounding in float32 and float64; outside scipy's lock tolerance
    (1e-7 rad) they are scipy's angles."""
    rng = np.random.default_rng(8)
    n = 64
    for d in (1e-12, 1e-9, 1e-6, 1e-4, 1e-2):
        e = np.stack(
            [rng.uniform(-3, 3, n), (np.pi / 2 - d) * rng.choice([-1, 1], n), rng.uniform(-3, 3, n)], -1
        )
        R = rot.euler_xyz_to_matrix(e)
        A = rot.rotvec_to_matrix(rng.normal(size=(n, 3)))
        if d >= 1e-6:
            wrapped = np.angle(
                np.exp(1j * (rot.matrix_to_euler_zyx(R) - Rotation.from_matrix(R).as_euler("ZYX")))
            )
            np.testing.assert_allclose(wrapped, 0.0, atol=1e-8)
        for dtype, tol in ((jnp.float32, 1e-6), (jnp.float64, 1e-14)):
            with jax.enable_x64(dtype == jnp.float64):
                for Rm in (
                    rot.rot6d_to_matrix(jnp.asarray(rot.matrix_to_rot6d(R), dtype)),
                    jnp.asarray(A, dtype) @ jnp.asarray(np.swapaxes(A, -1, -2) @ R, dtype),
                ):
                    back = rot.euler_xyz_to_matrix(rot.matrix_to_euler_zyx(Rm)[:, ::-1])
                    assert float(jnp.max(jnp.abs(back - Rm))) < tol
