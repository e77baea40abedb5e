"""The one lens model (mvbench.lens): against OpenCV (the independent reference, here and only
here), and the same source run by numpy, numba and JAX."""

import math

import cv2
import jax
import jax.numpy as jnp
import numba
import numpy as np
import pytest

from helpers import random_pinhole
from mvbench import lens

CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-15)
FISHEYE = np.array([0.05, -0.02, 0.004, -0.0007])


def _points_cam(rng, n=500, half_width=0.8):
    """Camera-frame points (mm) whose normalised coordinates lie within ±half_width (x) and ±0.55·that (y)."""
    xy = rng.uniform(-half_width, half_width, (n, 2)) * np.array([1.0, 0.55])
    z = rng.uniform(800, 2500, n)
    return np.concatenate([xy * z[:, None], z[:, None]], axis=1)


def _rel(ours, ref):
    return np.abs(ours - ref).max() / np.abs(ref).max()


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n_dist", [4, 5, 8])
def test_pinhole_projection_and_undistortion_match_opencv(seed, n_dist):
    rng = np.random.default_rng(seed)
    K, dist = random_pinhole(rng, n_dist)  # OpenCV has no skew term (test_camera checks ours)
    pc = _points_cam(rng)
    px = lens.project_camera_frame(pc, K, dist)
    ref, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
    assert _rel(px, ref.reshape(-1, 2)) < 1e-12
    xd, yd = lens.from_pixels(px[:, 0], px[:, 1], K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
    ours = lens.undistort_normalized(np.stack([xd, yd], -1), dist)
    ref = cv2.undistortPoints(px.reshape(-1, 1, 2), K, dist, criteria=CRITERIA).reshape(-1, 2)
    truth = pc[:, :2] / pc[:, 2:]
    assert _rel(ours, ref) < 1e-9 and _rel(ours, truth) < 1e-12


def test_fisheye_projection_and_undistortion_match_opencv():
    rng = np.random.default_rng(5)
    K = np.array([[620.0, 0.0, 640.0], [0, 618.0, 400.0], [0, 0, 1]])
    pc = _points_cam(rng, half_width=1.6)  # up to ~60° off axis
    px = lens.project_camera_frame(pc, K, FISHEYE, fisheye=True)
    ref, _ = cv2.fisheye.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, FISHEYE)
    assert _rel(px, ref.reshape(-1, 2)) < 1e-12
    xd, yd = lens.from_pixels(px[:, 0], px[:, 1], K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
    ours = lens.undistort_fisheye(np.stack([xd, yd], -1), FISHEYE)
    ref = cv2.fisheye.undistortPoints(px.reshape(-1, 1, 2), K, FISHEYE, criteria=CRITERIA).reshape(-1, 2)
    assert _rel(ours, ref) < 1e-9 and _rel(ours, pc[:, :2] / pc[:, 2:]) < 1e-12
    assert np.isnan(lens.undistort_fisheye(np.array([[np.nan, 0.3], [40.0, 0.0]]), FISHEYE)).all()


def test_nan_in_nan_out_and_leading_shapes():
    rng = np.random.default_rng(4)
    K, dist = random_pinhole(rng)
    pc = _points_cam(rng, 24).reshape(2, 3, 4, 3)
    pc[0, 1, 2] = np.nan
    for fisheye, d in ((False, dist), (True, FISHEYE)):
        px = lens.project_camera_frame(pc, K, d, fisheye=fisheye)
        assert px.shape == (2, 3, 4, 2) and np.isnan(px[0, 1, 2]).all() and np.isfinite(px).sum() == 46
    und = lens.undistort_normalized(
        lens.distort_normalized(pc[..., :2] / pc[..., 2:], lens.pad_dist(dist)), dist
    )
    assert und.shape == (2, 3, 4, 2) and np.isnan(und[0, 1, 2]).all() and np.isfinite(und).sum() == 46


def _inputs(n=200, seed=8):
    rng = np.random.default_rng(seed)
    _, dist = random_pinhole(rng)
    xy = rng.uniform(-0.8, 0.8, (n, 2)) * np.array([1.0, 0.55])
    return xy[:, 0], xy[:, 1], [float(v) for v in dist]


def test_one_source_numpy_numba_jax():
    """numba.njit of the very functions numpy runs gives the same numbers, and so does JAX (x64),
    for projection, both undistortion steps and the fisheye model."""
    x, y, d = _inputs()
    xd, yd = lens.distort_xy(x, y, *d)
    fns = {
        "distort": (lens.distort_xy, lambda f, i: f(x[i], y[i], *d), lambda f: f(x, y, *d)),
        "fixed_point": (
            lens.undistort_fixed_point_step,
            lambda f, i: f(xd[i], yd[i], xd[i], yd[i], *d),
            lambda f: f(xd, yd, xd, yd, *d),
        ),
        "newton": (
            lens.undistort_newton_step,
            lambda f, i: f(x[i] + 1e-3, y[i], xd[i], yd[i], *d),
            lambda f: f(x + 1e-3, y, xd, yd, *d),
        ),
        "newton_5term": (
            lens.undistort_newton_step,
            lambda f, i: f(x[i] + 1e-3, y[i], xd[i], yd[i], *d, False),
            lambda f: f(x + 1e-3, y, xd, yd, *d, False),
        ),
    }
    with jax.enable_x64(True):
        for name, (fn, scalar_call, array_call) in fns.items():
            ref = np.stack(array_call(fn))
            jitted = numba.njit(fn)
            nb_out = np.array([scalar_call(jitted, i) for i in range(x.size)]).T
            np.testing.assert_array_equal(nb_out, ref, err_msg=name)  # same IEEE operations, same order
            arrays, rest = _jax_args(name, x, y, xd, yd, d)
            jx = np.stack([np.asarray(v) for v in jax.jit(lambda *a: fn(*a, *rest))(*arrays)])
            np.testing.assert_allclose(jx, ref, rtol=1e-14, atol=1e-15, err_msg=name)
        fe = FISHEYE.tolist()
        ref = np.stack(lens.distort_fisheye_xy(2 * x, 2 * y, *fe, np.sqrt, np.arctan))
        fe_jit = numba.njit(lens.distort_fisheye_xy)

        @numba.njit
        def nb_fe(x, y, k1, k2, k3, k4):  # numba passes its math functions from compiled code
            return fe_jit(x, y, k1, k2, k3, k4, math.sqrt, math.atan)

        out = np.array([nb_fe(2 * x[i], 2 * y[i], *fe) for i in range(x.size)]).T
        np.testing.assert_allclose(out, ref, rtol=1e-15, atol=0)
        jx = jax.jit(lambda a, b: lens.distort_fisheye_xy(a, b, *fe, jnp.sqrt, jnp.arctan))(2 * x, 2 * y)
        np.testing.assert_allclose(np.stack([np.asarray(v) for v in jx]), ref, rtol=1e-14)
        assert nb_fe(0.0, 0.0, *fe) == (0.0, 0.0)


def _jax_args(name, x, y, xd, yd, d):
    """(traced arrays, constants) of one case of :func:`test_one_source_numpy_numba_jax`."""
    j = [jnp.asarray(v) for v in (x, y, xd, yd)]
    if name == "distort":
        return (j[0], j[1]), d
    if name == "fixed_point":
        return (j[2], j[3], j[2], j[3]), d
    return (j[0] + 1e-3, j[1], j[2], j[3]), d + ([False] if name == "newton_5term" else [])


def test_float32_stays_float32_in_numba_and_numpy():
    """``one`` typed float32 keeps numba's arithmetic in float32 (the refinement's SIMD path) and
    agrees with float64 to float32 precision."""
    x, y, d = _inputs(20)
    f32 = np.float32
    fn = numba.njit(lens.distort_xy)
    fn(f32(x[0]), f32(y[0]), *(f32(v) for v in d), True, f32(1.0))
    assert str(fn.nopython_signatures[0].return_type) == "UniTuple(float32 x 2)"
    ref = lens.distort_xy(x, y, *d)
    arr = lens.distort_xy(x.astype(f32), y.astype(f32), *(f32(v) for v in d), True, f32(1.0))
    assert arr[0].dtype == np.float32
    np.testing.assert_allclose(np.stack(arr), np.stack(ref), rtol=0, atol=1e-6)


def test_jax_projection_is_differentiable():
    rng = np.random.default_rng(7)
    K, dist = random_pinhole(rng)
    pc = _points_cam(rng, 64)
    R = cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0]
    t = np.array([10.0, -20.0, 30.0])
    X = (pc - t) @ R  # world points that map onto pc
    ref = lens.project_camera_frame(pc, K, dist)
    with jax.enable_x64(True):
        args = [jnp.asarray(a) for a in (X, K, dist, R, t)]
        out = jax.jit(lambda *a: lens.project_points(*a, xp=jnp))(*args)
        assert out.dtype == jnp.float64
        np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-12)

        def loss(X, K, dist, R, t):
            return jnp.sum(lens.project_points(X, K, dist, R, t, xp=jnp) ** 2)

        grads = jax.grad(loss, argnums=(0, 1, 2, 3, 4))(*args)
        assert all(g.shape == a.shape and bool(jnp.all(jnp.isfinite(g))) for g, a in zip(grads, args))
        for k in range(8):  # every distortion term's derivative against a central difference
            h = 1e-7
            dp, dm = dist.copy(), dist.copy()
            dp[k] += h
            dm[k] -= h
            fd = (
                float(loss(args[0], args[1], jnp.asarray(dp), *args[3:]))
                - float(loss(args[0], args[1], jnp.asarray(dm), *args[3:]))
            ) / (2 * h)
            assert abs(float(grads[2][k]) - fd) < 1e-5 * max(1.0, abs(fd))
        fe = jax.jit(
            lambda p: lens.project_camera_frame(p, jnp.asarray(K), jnp.asarray(FISHEYE), xp=jnp, fisheye=True)
        )(jnp.asarray(pc))
        np.testing.assert_allclose(
            np.asarray(fe), lens.project_camera_frame(pc, K, FISHEYE, fisheye=True), rtol=1e-12
        )


def test_pad_dist_and_bad_length():
    assert lens.pad_dist(np.ones(5)).tolist() == [1, 1, 1, 1, 1, 0, 0, 0]
    assert lens.pad_dist(np.ones((3, 4))).shape == (3, 8)
    with pytest.raises(ValueError, match="at most 8"):
        lens.pad_dist(np.zeros(9))
