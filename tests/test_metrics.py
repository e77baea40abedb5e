"""Metrics on hand-computable cases and against scipy / OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from mvbench import Camera, Rig
from mvbench.metrics import consistency, gc, mean_reprojection, pa_mpjpe, pck, reprojection_errors, umeyama


def small_rig():
    cams = []
    for c, (az, dist) in enumerate(
        [(0.0, (-0.2, 0.05, 0.001, 0.0, 0.0)), (1.8, (0.1, 0, 0, 0.002, 0)), (3.6, (-0.1, 0.02, 0, 0, 0.01))]
    ):
        center = 2500 * np.array([np.cos(az), np.sin(az), 0.6])
        z = -center / np.linalg.norm(center)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        cams.append(
            Camera(f"c{c}", (1280, 960), [[1100, 0, 640], [0, 1100, 480], [0, 0, 1]], dist, R, -R @ center)
        )
    return Rig(cams)


# ---- reprojection, GC ------------------------------------------------------------------------


def test_reprojection_errors_match_opencv_projection():
    rig = small_rig()
    rng = np.random.default_rng(0)
    X = rng.normal(0, 300, (4, 5, 3))
    kp = np.concatenate([rig.project(X) + [3.0, -4.0], np.ones((3, 4, 5, 1))], axis=-1)
    X[0, 0] = np.nan
    kp[1, 1, 1, :2] = np.nan
    err = reprojection_errors(rig, X, kp)
    assert err.shape == (3, 4, 5)
    assert np.all(np.isnan(err[:, 0, 0])) and np.isnan(err[1, 1, 1])
    np.testing.assert_allclose(err[np.isfinite(err)], 5.0, atol=1e-9)
    cam = rig.cameras[2]
    cv, _ = cv2.projectPoints(X[1:].reshape(-1, 3), cam.rvec, cam.t, cam.K, cam.dist)
    ours = kp[2, 1:, :, :2].reshape(-1, 2) - [3.0, -4.0]
    np.testing.assert_allclose(ours, cv.reshape(-1, 2), atol=1e-6)


def test_consistency_of_a_perfectly_consistent_model_is_zero_error():
    rig = small_rig()
    X = np.random.default_rng(1).normal(0, 300, (6, 4, 3))
    kp = np.concatenate([rig.project(X), np.full((3, 6, 4, 1), 0.9)], axis=-1)
    res = consistency(rig, kp)
    assert res["reproj_px"][0] < 1e-6 and res["reproj_px"][1] == 72
    assert res["gc5"] == (1.0, 72) and res["gc10"] == (1.0, 72)


def test_mean_reprojection_and_gc_hand_computed():
    err = np.array([1.0, 4.0, 5.0, 9.9, 10.0, np.nan, 2.0, 100.0])
    conf = np.array([0.9, 0.9, 0.8, 0.6, 0.51, 0.9, 0.5, 0.2])  # 0.5 and 0.2 fail the strict gate
    mean, n = mean_reprojection(err, conf)
    assert n == 5 and mean == pytest.approx((1 + 4 + 5 + 9.9 + 10) / 5)
    # gated: 1, 4, 5, 9.9, 10, NaN → six detections; NaN (no 3D point) is a miss
    assert gc(err, conf, 5) == (pytest.approx(2 / 6), 6)  # 5.0 is not < 5
    assert gc(err, conf, 10) == (pytest.approx(4 / 6), 6)
    assert gc(err, conf, 10.01) == (pytest.approx(5 / 6), 6)
    # a detection whose 2D is missing does not count at all when `detected` says so
    detected = np.array([True] * 5 + [False] + [True] * 2)
    assert gc(err, conf, 10, detected=detected) == (pytest.approx(4 / 5), 5)
    assert np.isnan(gc(err, np.zeros_like(conf), 5)[0]) and gc(err, np.zeros_like(conf), 5)[1] == 0


# ---- PCK -------------------------------------------------------------------------------------


def test_pck_hand_computed():
    ref = np.array([[[0, 0, 0.9], [10, 0, 0.3], [0, 10, 0.29], [5, 5, 1.0], [np.nan, 0, 1.0], [20, 20, 0.5]]])
    pred = np.array([[[3, 4], [10, 2.5], [0, 10], [np.nan, np.nan], [0, 0], [20, 30.0]]])
    # counted refs: 0 (dist 5), 1 (dist 2.5), 3 (NaN pred → miss), 5 (dist 10); 2 below gate, 4 NaN ref
    assert pck(pred, ref, 2) == (0.0, 4)
    assert pck(pred, ref, 2.5) == (pytest.approx(1 / 4), 4)
    assert pck(pred, ref, 5) == (pytest.approx(2 / 4), 4)
    assert pck(pred, ref, 10) == (pytest.approx(3 / 4), 4)
    assert pck(pred, ref, 10, joints=[0, 1, 2]) == (pytest.approx(1.0), 2)
    assert pck(pred, ref, 10, conf_gate=0.95) == (pytest.approx(0.0), 1)
    pred3 = np.concatenate([pred, np.zeros((1, 6, 1))], -1)  # a confidence channel is ignored
    assert pck(pred3, ref, 5) == pck(pred, ref, 5)


# ---- Umeyama / PA-MPJPE ----------------------------------------------------------------------


def random_similarity(rng):
    return rng.uniform(0.5, 2.0), Rotation.random(random_state=rng).as_matrix(), rng.normal(0, 500, 3)


def test_umeyama_recovers_known_similarity_batched():
    rng = np.random.default_rng(2)
    src = rng.normal(0, 200, (5, 11, 3))
    sims = [random_similarity(rng) for _ in range(5)]
    dst = np.stack([s * src[i] @ R.T + t for i, (s, R, t) in enumerate(sims)])
    s, R, t = umeyama(src, dst)
    for i, (s0, R0, t0) in enumerate(sims):
        assert s[i] == pytest.approx(s0, rel=1e-10)
        np.testing.assert_allclose(R[i], R0, atol=1e-10)
        np.testing.assert_allclose(t[i], t0, atol=1e-7)
        assert np.linalg.det(R[i]) == pytest.approx(1.0)


def test_umeyama_matches_scipy_procrustes_on_noisy_data_and_corrects_reflection():
    rng = np.random.default_rng(3)
    src = rng.normal(0, 200, (13, 3))
    s0, R0, t0 = random_similarity(rng)
    dst = s0 * src @ R0.T + t0 + rng.normal(0, 20, (13, 3))
    s, R, t = umeyama(src, dst)
    a, b = src - src.mean(0), dst - dst.mean(0)
    Rs, _ = orthogonal_procrustes(a, b)  # a @ Rs ≈ b, i.e. R = Rs.T
    np.testing.assert_allclose(R, Rs.T, atol=1e-9)
    Ra, _ = Rotation.align_vectors(b, a)
    np.testing.assert_allclose(R, Ra.as_matrix(), atol=1e-9)
    assert s == pytest.approx(np.sum(b * (a @ R.T)) / np.sum(a * a), rel=1e-9)
    np.testing.assert_allclose(t, dst.mean(0) - s * R @ src.mean(0), atol=1e-9)
    # a mirrored target: the best proper rotation, never a reflection
    mirrored = src * [1, 1, -1]
    _, Rm, _ = umeyama(src, mirrored)
    assert np.linalg.det(Rm) == pytest.approx(1.0)
    Rsc, _ = Rotation.align_vectors(mirrored - mirrored.mean(0), src - src.mean(0))
    np.testing.assert_allclose(Rm, Rsc.as_matrix(), atol=1e-8)


def test_pa_mpjpe_zero_for_similarity_and_known_offset():
    rng = np.random.default_rng(4)
    ref = rng.normal(0, 200, (3, 11, 3))
    s, R, t = random_similarity(rng)
    pred = (ref - t) @ R / s  # ref = s·R·pred + t exactly
    err, skipped = pa_mpjpe(pred, ref)
    assert skipped == 0 and np.max(err) < 1e-9
    # a symmetric pair of offsets along a principal axis leaves the optimal alignment at identity:
    # frame 0 of a symmetric configuration, joints ±e₁·a, ±e₂·b, ±e₃·c and the origin
    base = np.array(
        [[100, 0, 0], [-100, 0, 0], [0, 60, 0], [0, -60, 0], [0, 0, 30], [0, 0, -30], [0, 0, 0.0]]
    )
    pred = base.copy()
    pred[6] = [0, 0, 21.0]  # one joint (the centre) off by 21 mm along z
    err, _ = pa_mpjpe(pred[None], base[None])
    # closed form: the cross-covariance stays Σ base·baseᵀ (diagonal, the centre joint of ref is 0), so
    # R = I; the pred centroid moves to μ = (0, 0, 3); scale = Σ|base|² / Σ|pred − μ|²
    # = 29000 / (29000 + 6·3² + 18²); each joint's error is |s·(pred − μ) − base|
    mu = np.array([0, 0, 3.0])
    s = 29000 / (29000 + 6 * 9 + 18**2)
    expected = np.mean([np.linalg.norm((s - 1) * b - s * mu) for b in base[:6]] + [18 * s])
    assert err[0] == pytest.approx(expected, rel=1e-12)
    assert 5.0 < err[0] < 21.0


def test_pa_mpjpe_without_alignment_freedom_reports_offset_size():
    # ref has one joint displaced by d; with pred a scaled/rotated/translated copy of the original
    # shape, the error after optimal alignment is computed independently with scipy.
    rng = np.random.default_rng(5)
    shape = rng.normal(0, 150, (11, 3))
    ref = shape.copy()
    ref[4] += [0, 25.0, 0]
    s, R, t = random_similarity(rng)
    pred = s * shape @ R.T + t
    err, _ = pa_mpjpe(pred[None], ref[None])
    a, b = pred - pred.mean(0), ref - ref.mean(0)
    Rs, sv = orthogonal_procrustes(a, b)
    scale = sv / np.sum(a * a)
    expected = np.mean(np.linalg.norm(scale * a @ Rs - b, axis=1))
    assert err[0] == pytest.approx(expected, rel=1e-9)
    assert 0 < err[0] < 25.0


def test_pa_mpjpe_skips_frames_with_fewer_than_four_valid_joints():
    rng = np.random.default_rng(6)
    ref = rng.normal(0, 200, (4, 6, 3))
    pred = ref * 1.5 + 10
    ref[1, :3] = np.nan  # 3 valid joints → skipped
    pred[2, :2] = np.nan  # 4 valid joints → scored, over those 4
    ref[3] = np.nan  # none → skipped
    pred[0, 0] += [40, 0, 0]
    err, skipped = pa_mpjpe(pred, ref)
    assert skipped == 2 and np.isnan(err[1]) and np.isnan(err[3])
    assert err[2] < 1e-9 and err[0] > 1.0
    # the offset joint enters frame 0 only through the joints kept
    err_sub, _ = pa_mpjpe(pred[:1, 1:], ref[:1, 1:])
    assert err_sub[0] < 1e-9


def test_summarize_matches_numpy_scipy_and_drops_nan():
    from scipy import stats as sps

    from mvbench.metrics import niqr, summarize

    rng = np.random.default_rng(4)
    v = rng.lognormal(1.0, 0.5, 9)
    s = summarize(np.r_[np.nan, v, np.inf])
    assert s.n == 9
    assert s.median == pytest.approx(np.median(v), rel=1e-12)
    assert s.niqr == pytest.approx(0.7413 * sps.iqr(v), rel=1e-12) == niqr(v)
    assert s.std == pytest.approx(np.std(v, ddof=1), rel=1e-12)
    assert s.sem == pytest.approx(sps.sem(v), rel=1e-12)
    one, none = summarize(np.array([2.5, np.nan])), summarize(np.array([np.nan]))
    assert (one.n, one.median, one.niqr) == (1, 2.5, 0.0) and np.isnan(one.std) and np.isnan(one.sem)
    assert none.n == 0 and np.isnan(none.median) and np.isnan(niqr(np.array([])))


def test_evaluate_and_report_summaries_are_the_same_numbers():
    """summary.csv (mvbench.evaluate) and the report's summary table (reports.stats) share one
    definition: same median, nIQR, mean, std, count on the same per-infant table."""
    import pandas as pd

    from mvbench.evaluate.outputs import summary_table as eval_summary
    from mvbench.evaluate.score import METRICS
    from reports.stats import summary_table as report_summary

    rng = np.random.default_rng(5)
    rows = [
        (m, f"s{i}", metric, np.nan if (i + k) % 7 == 0 else rng.normal(10 * k + 1, 2), 5)
        for m in ("a", "b")
        for k, metric in enumerate(METRICS)
        for i in range(8)
    ]
    per_inf = pd.DataFrame(rows, columns=["model", "subject", "metric", "value", "n"])
    ev = eval_summary(per_inf, ["a", "b"]).set_index(["model", "metric"])
    rep = report_summary(per_inf).set_index(["model", "metric"])
    assert len(ev) == len(rep) == 2 * len(METRICS)
    for col_ev, col_rep in (
        ("median", "median"),
        ("niqr", "niqr"),
        ("mean", "mean"),
        ("std", "std"),
        ("n_infants", "n"),
    ):
        np.testing.assert_array_equal(ev[col_ev].to_numpy(), rep.loc[ev.index, col_rep].to_numpy())
    assert set(ev["n_infants"]) == {6, 7}  # NaN infants dropped
