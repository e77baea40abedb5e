"""The compiled scoring passes give the numpy formulations' values bit for bit (the numpy code is
written out here as the reference: gathered joints, widened copies, masks, numpy's sums)."""

from __future__ import annotations

import numpy as np
import pytest

from mvbench import Camera, Rig
from mvbench.evaluate.score import ScoreParams, multiview_sums, pa_sums
from mvbench.metrics import gc, mean_reprojection, pa_mpjpe, reprojection_errors
from mvbench.metrics.pck import pck_counts, pck_counts_paired
from mvbench.metrics.procrustes import pa_mpjpe_frames
from mvbench.metrics.reprojection import project_camera_points, rig_to_camera
from mvbench.synth import nominal_rig


def _rig_with_fisheye() -> Rig:
    rig = nominal_rig(np.random.default_rng(3), 4)
    cams = list(rig.cameras)
    cams[2] = Camera(
        cams[2].name,
        cams[2].size,
        cams[2].K,
        [0.05, -0.01, 0.002, -0.0005],
        cams[2].R,
        cams[2].t,
        fisheye=True,
    )
    return Rig(cams, rig.metadata)


def _body(rng, T, J):
    return rng.normal(0, 250, (T, J, 3)) + np.array([0.0, 0.0, 400.0])


def test_rig_to_camera_agrees_with_numpy_and_projection_is_numpys_values():
    rig = _rig_with_fisheye()
    rng = np.random.default_rng(0)
    X = _body(rng, 30, 17)
    X[3, 4] = np.nan
    # the compiled transform: numpy's values to rounding (a numpy that sums in another order differs
    # in the last bits), NaN where the point is NaN
    for pts in (X, X.astype(np.float32), X[:, ::2]):  # float64, float32, strided
        got = rig_to_camera(rig, pts)
        assert got.shape == (4,) + pts.shape and np.array_equal(
            np.isnan(got), np.isnan(rig.world_to_camera(pts))
        )
        np.testing.assert_allclose(got, rig.world_to_camera(pts), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(project_camera_points(rig, rig.world_to_camera(X)), rig.project(X))
    strided = Rig(
        [Camera(c.name, c.size, c.K, c.dist, np.asfortranarray(c.R), c.t, c.fisheye) for c in rig.cameras]
    )
    assert not strided.cameras[0].R.flags.c_contiguous
    np.testing.assert_allclose(rig_to_camera(strided, X), strided.world_to_camera(X), rtol=1e-12, atol=1e-9)


def _multiview_numpy(rig, kp2d, points, gate):
    """The multi-view sums as numpy computed them before the compiled pass."""
    err = reprojection_errors(rig, points, kp2d)
    detected = np.isfinite(kp2d[..., :2]).all(-1)
    conf = np.where(detected, np.nan_to_num(kp2d[..., 2], nan=0.0), 0.0)
    mean, n = mean_reprojection(err, conf, gate=gate)
    out = {"reproj_px": (mean * n if n else 0.0, n)}
    for d in (5, 10):
        frac, n = gc(err, conf, d, gate=gate)
        out[f"gc{d}"] = (frac * n if n else 0.0, n)
    C = err.shape[0]
    gated = (conf > gate).reshape(C, -1)
    e = err.reshape(C, -1)
    with np.errstate(invalid="ignore"):
        rep = gated & np.isfinite(e)
        per = dict(
            gated=gated.sum(1).tolist(),
            reprojected=rep.sum(1).tolist(),
            reproj_sum_px=np.where(rep, e, 0.0).sum(1).tolist(),
            gc5_hits=(gated & (e < 5)).sum(1).tolist(),
            gc10_hits=(gated & (e < 10)).sum(1).tolist(),
        )
    return out, per


def test_multiview_sums_bit_identical_to_numpy_with_missing_data_and_a_fisheye_camera():
    rig = _rig_with_fisheye()
    rng = np.random.default_rng(1)
    T, Jm = 40, 12
    joints = np.array([0, 2, 3, 5, 7, 8, 11])
    X = _body(rng, T, joints.size)
    X[rng.random((T, joints.size)) < 0.1] = np.nan  # points not triangulated
    kp = np.empty((len(rig), T, Jm, 3), dtype=np.float32)
    kp[:, :, joints, :2] = rig.project(X) + rng.normal(0, 4, (len(rig), T, joints.size, 2))
    kp[..., 2] = rng.uniform(0, 1, kp.shape[:-1])
    kp[rng.random(kp.shape[:-1]) < 0.1, :2] = np.nan  # detections missing (confidence kept)
    kp[rng.random(kp.shape[:-1]) < 0.05, 2] = np.nan
    kp[1] = np.nan  # a camera without output
    want, want_per = _multiview_numpy(rig, kp[:, :, joints], X, 0.5)
    got, got_per = multiview_sums(rig, kp, X, ScoreParams(), joints=joints)
    assert got == want and got_per == want_per
    assert want["gc5"][1] > 100 and 0 < want["gc5"][0] < want["gc10"][0]
    got2, _ = multiview_sums(rig, kp[:, :, joints], X, ScoreParams())  # joints already selected
    assert got2 == want


def test_pa_mpjpe_frames_bit_identical_to_pa_mpjpe_and_classifies_frames():
    rng = np.random.default_rng(2)
    F, Jm = 300, 9
    joints = np.array([8, 1, 4, 6, 0])
    ref = _body(rng, F, joints.size)
    pred = np.full((F, Jm, 3), np.nan)
    pred[:, joints] = (
        1.2 * ref @ np.linalg.qr(rng.normal(size=(3, 3)))[0].T + 30 + rng.normal(0, 15, ref.shape)
    )
    pred[rng.random((F, Jm)) < 0.15] = np.nan
    ref[rng.random((F, joints.size)) < 0.15] = np.nan
    pred[:20] = np.nan  # no 3D from the model: nothing to score
    for p in (pred, pred.astype(np.float32)):
        err, status = pa_mpjpe_frames(p, joints, ref, min_joints=4)
        want, _ = pa_mpjpe(p[:, joints].astype(np.float64), ref, min_joints=4)
        np.testing.assert_array_equal(err, np.where(status == 2, want, np.nan))
        assert (status[:20] == 0).all() and set(np.unique(status[20:])) == {1, 2}
        np.testing.assert_array_equal(np.isfinite(want[20:]), status[20:] == 2)
    with pytest.raises(ValueError):
        pa_mpjpe_frames(pred, np.array([0, 9]), ref[:, :2])


def test_pa_sums_counts_scored_and_skipped_frames():
    rng = np.random.default_rng(4)
    C, T, J = 2, 25, 6
    ref = _body(rng, C * T, J).reshape(C, T, J, 3)
    pred = (ref + rng.normal(0, 10, ref.shape)).astype(np.float32)
    pred[0, :5] = np.nan  # no 3D: not counted
    pred[1, :3, :3] = np.nan  # 3 valid joints < min_joints 4: skipped
    (total, n), skipped = pa_sums(pred, ref, ScoreParams())
    err, _ = pa_mpjpe(pred.reshape(-1, J, 3).astype(np.float64), ref.reshape(-1, J, 3))
    ok = np.isfinite(err)
    assert n == 2 * T - 5 - 3 and skipped == 3 and total == float(err[ok].sum())


def test_pck_counts_paired_equals_the_gathered_pck_counts():
    rng = np.random.default_rng(5)
    ref = np.concatenate([rng.uniform(0, 1000, (3, 50, 20, 2)), rng.uniform(0, 1, (3, 50, 20, 1))], -1)
    ref = ref.astype(np.float32)
    ref[rng.random(ref.shape[:-1]) < 0.1, :2] = np.nan
    src, dst = np.array([0, 3, 4, 6]), np.array([5, 1, 19, 2])
    pred = np.full((3, 50, 7, 3), np.nan, dtype=np.float32)
    pred[..., src, :2] = ref[..., dst, :2] + rng.normal(0, 4, (3, 50, 4, 2))
    pred[rng.random(pred.shape[:-1]) < 0.1] = np.nan
    radii = [2.0, 5.0, 10.0]
    want = pck_counts(pred[..., src, :2], ref[..., dst, :], radii, conf_gate=0.3)
    got = pck_counts_paired(pred, src, ref, dst, radii, conf_gate=0.3)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert 0 < want[0][0].sum() < want[0][2].sum() <= want[1].sum()
