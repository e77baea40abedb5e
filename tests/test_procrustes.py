"""The closed-form (Horn quaternion) similarity fit against the SVD form and scipy, on random and
degenerate inputs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mvbench.metrics import pa_mpjpe, umeyama

from helpers import umeyama_svd


def _pa_svd(pred, ref, min_joints=4):
    """PA-MPJPE per frame by the SVD fit (the implementation before the closed form)."""
    ok = np.isfinite(pred).all(-1) & np.isfinite(ref).all(-1)
    s, R, t = umeyama_svd(pred, ref, ok)
    aligned = s[:, None, None] * np.einsum("fij,fnj->fni", R, pred) + t[:, None, :]
    with np.errstate(invalid="ignore"):
        d = np.where(ok, np.linalg.norm(aligned - ref, axis=-1), 0.0)
        err = d.sum(-1) / ok.sum(-1)
    return np.where((ok.sum(-1) >= min_joints) & np.isfinite(err), err, np.nan)


def _cases(F=400, J=11, seed=0):
    rng = np.random.default_rng(seed)
    src = rng.normal(0, 200, (F, J, 3)) + rng.normal(0, 800, (F, 1, 3))
    R = Rotation.random(F, random_state=seed).as_matrix()
    s = rng.uniform(0.3, 3.0, F)
    dst = s[:, None, None] * np.einsum("fij,fnj->fni", R, src) + rng.normal(0, 500, (F, 1, 3))
    dst += rng.normal(0, 1, (F, 1, 1)) ** 2 * rng.normal(0, 30, (F, J, 3))  # from exact to very noisy
    src[0] = np.linspace(-1, 1, J)[:, None] * [100.0, 50, 20] + 7  # collinear source
    src[1, :, 2] = 3.0  # coplanar source
    dst[2] = src[2] * [1, 1, -1]  # the target mirrored: the best fit is a rotation, not the mirror
    dst[3] = src[3] @ np.diag([1.0, -1, -1]).T * 0.5 + 1  # a rotation by 180°
    src[4, 2:5] = np.nan  # NaN joints
    dst[5, 7] = np.nan
    src[6, 3:] = np.nan  # 3 joints: fitted, but PA-MPJPE skips the frame
    dst[7] = dst[7, :1]  # every target joint the same point: scale 0
    src[8] = np.nan  # nothing
    dst[9, :, 2] = 0.0  # coplanar target
    src[10] *= 1e-3  # metres against millimetres
    dst[11] *= 1e4
    return src, dst


def test_pa_mpjpe_agrees_with_the_svd_fit_to_1e_6_mm():
    for seed in range(3):
        src, dst = _cases(seed=seed)
        err, skipped = pa_mpjpe(src, dst)
        ref = _pa_svd(src, dst)
        assert np.array_equal(np.isnan(err), np.isnan(ref)) and skipped == int(np.isnan(ref).sum())
        assert np.isnan(err[[6, 8]]).all()
        assert np.nanmax(np.abs(err - ref)) <= 1e-6
        assert err[7] == pytest.approx(np.mean(np.linalg.norm(dst[7] - dst[7, 0], axis=-1)), abs=1e-6)


def test_umeyama_aligns_like_the_svd_fit_and_always_rotates():
    src, dst = _cases(seed=4)
    s, R, t = umeyama(src, dst)
    s0, R0, t0 = umeyama_svd(src, dst)
    assert np.array_equal(np.isnan(s), np.isnan(s0)) and np.isnan(s[8])
    fit = ~np.isnan(s)
    aligned = s[:, None, None] * np.einsum("fij,fnj->fni", R, src) + t[:, None]
    aligned0 = s0[:, None, None] * np.einsum("fij,fnj->fni", R0, src) + t0[:, None]
    scale = np.nanmax(np.abs(dst[fit]), axis=(1, 2))  # the aligned points agree to rounding of their size
    assert np.all(np.nanmax(np.abs(aligned[fit] - aligned0[fit]), axis=(1, 2)) <= 1e-12 * scale + 1e-9)
    np.testing.assert_allclose(s[fit], s0[fit], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R[fit]), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("fji,fjk->fik", R[fit], R[fit]), np.broadcast_to(np.eye(3), R[fit].shape), atol=1e-12
    )
    # where the rotation is determined (not a collinear source, not a single-point target), it is the same one
    determined = fit.copy()
    determined[[0, 7]] = False
    np.testing.assert_allclose(R[determined], R0[determined], atol=1e-8)
    # scipy's rotation-only fit of the centred points, frame by frame, where the rotation is determined
    for f in (1, 2, 3, 9, 12, 13):
        a, b = src[f] - src[f].mean(0), dst[f] - dst[f].mean(0)
        Rs, _ = Rotation.align_vectors(b, a)
        np.testing.assert_allclose(R[f], Rs.as_matrix(), atol=1e-8)


def test_leading_batch_dims_and_valid_mask():
    src, dst = _cases(F=24, seed=5)
    valid = np.random.default_rng(5).random(src.shape[:2]) < 0.8
    s, R, t = umeyama(src.reshape(4, 6, 11, 3), dst.reshape(4, 6, 11, 3), valid.reshape(4, 6, 11))
    s0, R0, t0 = umeyama_svd(src, dst, valid)
    assert s.shape == (4, 6) and R.shape == (4, 6, 3, 3) and t.shape == (4, 6, 3)
    np.testing.assert_allclose(s.ravel(), s0, rtol=1e-9)
    s1, _, _ = umeyama(src[:0], dst[:0])
    assert s1.shape == (0,)
    err, skipped = pa_mpjpe(src[:0], dst[:0])
    assert err.shape == (0,) and skipped == 0
