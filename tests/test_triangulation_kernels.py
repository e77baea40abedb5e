"""The compiled triangulation stages against independent references (numpy, OpenCV)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from mvbench import Rig
from mvbench.triangulation._kernels import KernelRig
from mvbench.triangulation._kernels._undistort import gate_block
from mvbench.triangulation._kernels._weiszfeld import weiszfeld_block
from mvbench.triangulation import triangulate

from helpers import add_outliers, err3d, make_rig, observe

RATIONAL_DIST = (-0.28, 0.09, 0.0015, -0.001, -0.01, 0.05, -0.02, 0.004)  # OpenCV's 8-term model


@pytest.mark.parametrize("dist", [(-0.32, 0.11, 0.002, -0.0015, -0.015), RATIONAL_DIST])
def test_gate_and_undistortion_match_opencv(dist):
    """The block undistortion (5-term and rational paths, with the scalar fallback) against
    cv2.undistortPoints iterated to convergence, over the whole image, and the usable flags."""
    rng = np.random.default_rng(3)
    Kmat = np.array([[1400.0, 0.0, 955.0], [0.0, 1402.0, 548.0], [0.0, 0.0, 1.0]])
    C, N = 2, 4000
    kp = np.empty((C, N, 3))
    kp[..., 0] = rng.uniform(0, 1920, (C, N))
    kp[..., 1] = rng.uniform(0, 1080, (C, N))
    kp[..., 2] = rng.uniform(0, 1, (C, N))
    kp[0, :5, 0] = np.nan
    kp[1, 5:10, 2] = np.inf
    d = np.zeros(8)
    d[: len(dist)] = dist
    dist8 = np.tile(d, (C, 1))
    intr = np.tile([Kmat[0, 0], Kmat[1, 1], Kmat[0, 2], Kmat[1, 2], 0.0], (C, 1))
    B = N
    pu, pv, pc = np.empty((C, B)), np.empty((C, B)), np.empty(B)
    xs, ys, res, m = np.empty((C, B)), np.empty((C, B)), np.empty((C, B)), np.empty((C, B))
    rig = KernelRig(intr, dist8, np.zeros((C, 3, 3)), np.zeros((C, 3)), np.zeros(3), 1.0, np.full(C, np.inf))
    gate_block(kp, 0, N, 0.5, rig, pu, pv, pc, xs, ys, res, m)

    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    for c in range(C):
        ok = np.isfinite(kp[c]).all(axis=1) & (kp[c, :, 2] >= 0.5)
        np.testing.assert_array_equal(m[c] > 0, ok)
        src = np.nan_to_num(kp[c, :, :2]).reshape(-1, 1, 2)
        ref = cv2.undistortPoints(src, Kmat, np.array(dist), R=None, P=None, criteria=crit).reshape(-1, 2)
        assert np.max(np.abs(xs[c, ok] - ref[ok, 0])) < 1e-12
        assert np.max(np.abs(ys[c, ok] - ref[ok, 1])) < 1e-12


def test_noise_free_recovery_with_the_rational_model():
    rig = make_rig(5, seed=30)
    rig = Rig([dataclasses.replace(cam, dist=np.array(RATIONAL_DIST)) for cam in rig.cameras])
    assert np.all(rig.dist[:, 5:] != 0)
    X = np.random.default_rng(31).normal(0, 300, (500, 3))
    kp = observe(rig, X)
    for kw in (dict(method="dlt"), dict(refine=False), {}):
        assert np.max(err3d(triangulate(rig, kp, **kw), X)) < 1e-6


def _converged_median(P):
    y = P.mean(axis=0)
    for _ in range(5000):
        d = np.maximum(np.linalg.norm(P - y, axis=1), 1e-12)
        y = (P / d[:, None]).sum(axis=0) / (1 / d).sum()
    return y


def test_weiszfeld_block_reaches_the_geometric_median():
    """Clusters with far outliers, one- and two-point sets and empty sets, against a fully
    converged float64 Weiszfeld; the kernel stops at a 1e-2 mm step, so within 0.1 mm."""
    rng = np.random.default_rng(4)
    Kp, B = 28, 128
    P = rng.normal(0, 2.0, (B, Kp, 3)) + rng.normal(0, 300, (B, 1, 3))
    far = rng.random((B, Kp)) < 0.25  # a quarter of the pair points 50–500 mm off
    P += far[..., None] * rng.normal(0, 1, (B, Kp, 3)) * rng.uniform(50, 500, (B, Kp, 1))
    valid = rng.random((B, Kp)) < 0.9
    valid[0] = False  # no valid pair
    valid[1] = False
    valid[1, 3] = True  # one
    valid[2] = False
    valid[2, [4, 9]] = True  # two: any point of the segment is a median; the centroid is kept
    Q = np.ascontiguousarray(np.where(valid[..., None], P, 0.0).transpose(2, 1, 0), dtype=np.float32)
    qm = np.ascontiguousarray(valid.T, dtype=np.float32)
    y = np.empty((3, B))
    Qc, qmc = np.empty((2, 3, Kp, B), np.float32), np.empty((2, Kp, B), np.float32)
    z, s = np.empty((3, B), np.float32), np.empty((5, B), np.float32)
    weiszfeld_block(Q, qm, B, 1e-2, y, (Qc, qmc, z, s, np.empty(B, np.int64), np.empty(B, np.int64)))
    assert np.isnan(y[:, 0]).all()
    np.testing.assert_allclose(y[:, 1], P[1, 3], atol=1e-3)
    np.testing.assert_allclose(y[:, 2], P[2, [4, 9]].mean(axis=0), atol=1e-3)
    errs = [np.linalg.norm(y[:, b] - _converged_median(P[b, valid[b]])) for b in range(3, B)]
    assert max(errs) < 0.1


def _pair_points_of_the_kernel(rig, kp):
    """Every pair point of every point as the kernels compute it: ``(Q [N, K, 3] world mm, valid
    [N, K], pairs)``, through the gate, the normal equations and the pair stage on each block."""
    import numba as nb

    from mvbench.triangulation._kernels._common import BLOCK
    from mvbench.triangulation._kernels._driver import _pairs_of
    from mvbench.triangulation._kernels._pairs import pairs_block
    from mvbench.triangulation._kernels._solve import normal_block
    from mvbench.triangulation._triangulate import _prepare

    @nb.njit(error_model="numpy")
    def run(kp, krig, Q_out, qm_out):
        C, N, B = kp.shape[0], kp.shape[1], BLOCK
        pa, pb, _ = _pairs_of(C)
        K = pa.shape[0]
        pu, pv, pc = np.empty((C, B)), np.empty((C, B)), np.empty(B)
        xs, ys, res, m = np.empty((C, B)), np.empty((C, B)), np.empty((C, B)), np.empty((C, B))
        G, Q, qm = np.empty((C, 10 * B)), np.empty((3, K, B), np.float32), np.empty((K, B), np.float32)
        scratch = (
            np.empty((14, B)),
            np.empty((2, B), np.int64),
            np.empty((14, B), np.float32),
            np.empty((2, B), np.int64),
        )
        for n0 in range(0, N, B):
            nb_ = min(N, n0 + B) - n0
            gate_block(kp, n0, nb_, 0.5, krig, pu, pv, pc, xs, ys, res, m)
            normal_block(xs, ys, m, krig, nb_, G)
            pairs_block(
                G,
                m,
                pa,
                pb,
                nb_,
                Q,
                qm,
                krig,
                True,
                np.empty((2, 4, 4)),
                np.empty(16 * B, np.float32),
                scratch,
            )
            for i in range(K):
                for j in range(nb_):
                    qm_out[n0 + j, i] = qm[i, j]
                    for d in range(3):
                        Q_out[n0 + j, i, d] = Q[d, i, j] * krig.scale + krig.center[d]

    _, kp2, _, krig = _prepare(rig, kp)
    N, C = kp2.shape[1], len(rig)
    pairs = [(a, b) for a in range(C) for b in range(a + 1, C)]
    Q, qm = np.empty((N, len(pairs), 3)), np.empty((N, len(pairs)))
    run(kp2, krig, Q, qm)
    return Q, qm > 0, pairs


def test_pair_points_match_the_two_view_svd_on_inconsistent_data():
    """Each pair's point (one inverse-iteration step where the a-priori bound on its convergence
    ratio allows, more where not, Newton and the exact eigensolver where those fail) against the
    smallest right singular vector of its four homogeneous rows (world mm, OpenCV-undistorted
    detections), on a rig with two biased cameras, gross outliers and two nearly coincident
    cameras (a 3° baseline: a poorly conditioned pair): within PAIR_TOL (~0.03 mm) where the
    ratio is small, and within 0.1 mm everywhere."""
    rig = make_rig(6, seed=51)
    cams = list(rig.cameras)
    c0 = cams[0]
    turn = cv2.Rodrigues(np.array([0.0, np.radians(3.0), 0.0]))[0]
    cams[1] = dataclasses.replace(
        c0, name="cam_near", R=c0.R @ turn.T, t=c0.t
    )  # cam 0 turned 3° about the origin
    rig = Rig(cams)
    X = np.random.default_rng(52).normal(0, 300, (600, 3))
    kp = observe(rig, X, noise_px=2.0, seed=53)
    kp[2, :, :2] += (-12.0, -1.0)
    kp[3, :, :2] += (-13.0, -10.0)
    kp, _ = add_outliers(kp, frac=0.05, seed=54)
    Q, valid, pairs = _pair_points_of_the_kernel(rig, kp)
    xy = np.stack(
        [
            cv2.undistortPoints(
                np.ascontiguousarray(kp[c, :, None, :2]),
                cam.K,
                cam.dist,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14),
            )[:, 0]
            for c, cam in enumerate(rig.cameras)
        ]
    )
    err = []
    for k, (a, b) in enumerate(pairs):
        rows = []
        for c in (a, b):
            P = np.hstack([rig.cameras[c].R, rig.cameras[c].t[:, None]])
            rows += [xy[c, :, :1] * P[2] - P[0], xy[c, :, 1:] * P[2] - P[1]]
        A = np.stack(rows, axis=1)  # [N, 4, 4]
        v = np.linalg.svd(A)[2][:, -1]
        ref = v[:, :3] / v[:, 3:]
        ok = valid[:, k] & (np.abs(ref) < 1e5).all(axis=1)
        err.append(np.linalg.norm(Q[ok, k] - ref[ok], axis=1))
    err = np.concatenate(err)
    assert err.size > 0.9 * len(X) * len(pairs)
    assert np.percentile(err, 99) < 0.03 and np.max(err) < 0.1


def test_refinement_weights_match_a_float64_reprojection():
    """The first refinement round's weights (computed in float32) against exp(−e²/σ²) of the
    float64 reprojection of the published point."""
    rig = make_rig(6, seed=32)
    X = np.random.default_rng(33).normal(0, 300, (400, 3))
    kp = observe(rig, X, noise_px=4.0, seed=34)
    kp[2, :50, :2] += 25.0  # moderate outliers: weights in the steep part of the curve
    kp[0, 60:70, 2] = 0.0
    pub = triangulate(rig, kp, refine=False).points
    one = triangulate(rig, kp, refine=True, sigma_px=10.0, refine_iters=1)
    e2 = np.sum((rig.project(pub) - kp[..., :2]) ** 2, axis=-1)
    ref = np.where(kp[..., 2] >= 0.5, np.exp(-e2 / 10.0**2), 0.0)
    assert np.max(np.abs(one.weights - ref)) < 1e-4  # float32: ~2e-4 px of reprojection
    assert np.min(ref[ref > 0]) < 0.01 and np.max(ref) > 0.9
    # adaptive: per camera, the published weight × exp(−|r − b_c|²/σ_c²), b_c the camera's median
    # residual, σ_c = max(3 px, 8 × its robust scale about b_c)
    ada = triangulate(rig, kp, refine=True, refine_iters=1)
    r = kp[..., :2] - rig.project(pub)
    use = kp[..., 2] >= 0.5
    b = np.stack([np.median(r[c][use[c]], axis=0) for c in range(6)])
    e2b = np.sum((r - b[:, None]) ** 2, axis=-1)
    sig = np.array(
        [max(3.0, 8.0 * np.median(np.sqrt(e2b[c][use[c]])) / np.sqrt(2 * np.log(2))) for c in range(6)]
    )
    np.testing.assert_allclose(ada.sigma_px, sig, rtol=1e-6)  # the kernel keeps the residuals in float32
    w_pub = triangulate(rig, kp).weights
    ref = np.where(use, w_pub * np.exp(-e2b / sig[:, None] ** 2), 0.0)
    assert np.max(np.abs(ada.weights - ref)) < 1e-4


@pytest.mark.parametrize("refine", [False, True])
def test_points_are_independent_of_their_position_in_the_batch(refine):
    """Blocks, tasks, compaction and remainder loops must not leak between points: a permuted
    batch and single points give the same answers (to the float32 Weiszfeld's last bits)."""
    rig = make_rig(7, seed=35)
    X = np.random.default_rng(36).normal(0, 300, (1000, 3))
    kp, _ = add_outliers(observe(rig, X, noise_px=1.0, seed=37), frac=0.1, seed=38)
    kp[3, ::7, :2] = np.nan
    kp[:5, 900:, 2] = 0.0  # two-camera points
    kp[:6, 950:, 2] = 0.0  # one-camera points
    kw = dict(refine=refine, sigma_px=10.0)  # a fixed σ: the adaptive one is a property of the whole batch
    full = triangulate(rig, kp, **kw)
    perm = np.random.default_rng(39).permutation(1000)
    shuf = triangulate(rig, kp[:, perm], **kw)
    np.testing.assert_array_equal(np.isnan(shuf.points), np.isnan(full.points[perm]))
    np.testing.assert_allclose(shuf.points, full.points[perm], atol=1e-6)
    np.testing.assert_allclose(shuf.weights, full.weights[:, perm], atol=1e-6)
    for n in (0, 499, 901, 960):
        one = triangulate(rig, kp[:, n : n + 1], **kw)
        np.testing.assert_allclose(one.points[0], full.points[n], atol=1e-6)
        assert one.n_cameras[0] == full.n_cameras[n]
    assert full.n_failed == 50 and np.all(full.n_cameras[950:] == 1)


def test_kernel_cache_is_refreshed_when_any_source_changes(tmp_path):
    """numba checks only a cached function's own file: a caller compiled with a callee from another
    file keeps the callee's old code after that file changed (shown first, in a process without
    the refresh), unless the digest of both sources empties the cache when either changed."""
    import os
    import subprocess
    import sys
    import textwrap

    (tmp_path / "callee.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef g():\n    return 1\n")
    (tmp_path / "caller.py").write_text(
        "import numba\nfrom callee import g\n\n@numba.njit(cache=True)\ndef f():\n    return g()\n"
    )
    script = textwrap.dedent(f"""
        import sys
        from pathlib import Path
        sys.path.insert(0, {str(tmp_path)!r})
        import callee, caller
        from mvbench._numba_cache import refresh_if_sources_changed
        if sys.argv[1] == "refresh":
            print(refresh_if_sources_changed([caller, callee], Path({str(tmp_path)!r}) / "__pycache__" / "s.sha256"))
        print(caller.f())
    """)

    def run(mode):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
        out = subprocess.run(
            [sys.executable, "-c", script, mode], capture_output=True, text=True, env=env, check=True
        )
        return out.stdout.split()

    assert run("refresh") == ["True", "1"]  # no stamp yet
    assert run("refresh") == ["False", "1"]
    (tmp_path / "callee.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef g():\n    return 2\n")
    assert run("plain") == ["1"]  # numba alone: the caller's stale code from its cache
    assert run("refresh") == ["True", "2"]  # emptied and compiled afresh
    assert run("refresh") == ["False", "2"]  # and cached again


def test_branch_free_exp_matches_libm():
    """The kernels' vectorisable float32 exp (the published weights' and the refinement's) against
    numpy's float64 exp on [−800, 0]: within 2.5e-7 relative, exactly 0 below the subnormal
    threshold, NaN kept, exp(0) = 1."""
    from mvbench.triangulation._kernels._weights import (
        EXP32_F,
        EXP32_I,
        F32_EXP_MIN,
        F32_INV_FACTORIAL,
        exp_nonpos,
    )

    rng = np.random.default_rng(70)
    x = -np.concatenate(
        [rng.exponential(2.0, 5000), rng.uniform(0.0, 800.0, 5000), [0.0, 87.3, 87.4, np.inf]]
    )
    x = np.append(x, np.nan)
    xf = x.astype(np.float32)
    out, scratch = np.empty_like(xf), xf.copy()
    exp_nonpos(scratch, out, xf.size, scratch, scratch.view(np.int32), EXP32_F, EXP32_I, F32_INV_FACTORIAL)
    reff = np.where(xf < np.float32(F32_EXP_MIN), 0.0, np.exp(xf.astype(np.float64)))
    pos = reff > 0
    assert np.max(np.abs(out[pos] - reff[pos]) / reff[pos]) < 2.5e-7
    assert np.all(out[(reff == 0) & ~np.isnan(xf)] == 0.0) and np.isnan(out[-1]) and out[xf == 0.0][0] == 1.0
