"""The optional temporal reference against a synthetic trajectory with known truth."""

from __future__ import annotations

import numpy as np

from mvbench.triangulation import smooth_trajectories, whittaker_lambda


def _truth(T=600, J=5, fps=30.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(T) / fps
    f = rng.uniform(0.3, 1.5, (J, 3))
    ph = rng.uniform(0, 2 * np.pi, (J, 3))
    return 100.0 * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]), fps


def test_whittaker_lambda_half_gain_at_the_cutoff():
    lam = whittaker_lambda(6.0, 30.0)
    w = 2 * np.pi * 6.0 / 30.0
    assert abs(1 / (1 + lam * (2 - 2 * np.cos(w)) ** 2) - 0.5) < 1e-12


def test_smoothing_beats_per_frame_and_fills_short_gaps():
    X, fps = _truth()
    rng = np.random.default_rng(1)
    noisy = X + rng.normal(0, 3.0, X.shape)
    out = rng.random(X.shape[:2]) < 0.03  # gross per-frame errors (a wrong pair of cameras)
    noisy[out] += rng.normal(0, 80.0, (out.sum(), 3))
    conf = np.ones(X.shape[:2])
    noisy[100:106, 2] = np.nan  # a 0.2 s gap: filled
    noisy[300:330, 1] = np.nan  # a 1 s gap: left NaN
    sm = smooth_trajectories(noisy, conf, fps, cutoff_hz=4.0, max_gap_s=0.5)
    e = np.linalg.norm(noisy - X, axis=-1)
    e_temp = np.nanmean(np.linalg.norm(sm - X, axis=-1))
    assert e_temp < 0.4 * np.nanmean(e) and e_temp < 0.7 * np.nanmean(
        e[~out]
    )  # better than the inliers alone
    plain = smooth_trajectories(noisy, conf, fps, cutoff_hz=4.0, max_gap_s=0.5, iters=1)  # not robust
    assert e_temp < 0.6 * np.nanmean(np.linalg.norm(plain - X, axis=-1))
    gap = np.linalg.norm(sm[100:106, 2] - X[100:106, 2], axis=-1)
    lin = sm[99, 2] + (sm[106, 2] - sm[99, 2]) * (np.arange(1, 7) / 7)[:, None]  # straight across the gap
    assert np.isfinite(gap).all() and gap.max() < 15.0
    assert gap.max() < 0.5 * np.linalg.norm(lin - X[100:106, 2], axis=-1).max()
    assert np.isnan(sm[300:330, 1]).all() and np.isfinite(sm[330:, 1]).all()


def test_cli_temporal_is_recorded_and_fills_a_missing_frame(tmp_path, capsys):
    from mvbench.triangulation import read_triangulation
    from helpers import make_rig, run_cli, write_session

    rig = make_rig(3, seed=60, dist=(-0.1, 0.01, 0, 0, 0))
    X, _ = _truth(T=40, J=17, fps=30.0)
    frames = [np.r_[0:20, 21:40]] * 3  # frame 20 missing in every camera
    sess = write_session(tmp_path, rig, X, frames)
    assert run_cli(["triangulate", str(sess / "rec01"), "--source", "sapiens", "--temporal", "6"]) == 0
    tri, meta = read_triangulation(sess / "rec01" / "triangulated" / "sapiens.npz")
    assert "temporal smoothing 6 Hz" in meta["settings"] and meta["temporal_hz"] == 6.0
    np.testing.assert_array_equal(meta["frame_index"], np.arange(40) * 5)  # the regular grid, frame 20 back
    assert np.isfinite(tri.points[20]).all() and np.all(tri.n_cameras[20] == 0)
    assert np.max(np.linalg.norm(tri.points - X, axis=-1)) < 5.0
