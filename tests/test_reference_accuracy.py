"""mvbench.evaluate.accuracy: a reference in a calibrated world frame against a known truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mvbench.evaluate import error_summary_mm, reference_errors_mm


def _world(seed=0):
    """Truth points and camera centres, and a similarity (s, R, t) that maps true → calibrated."""
    rng = np.random.default_rng(seed)
    truth_frames = np.arange(0, 40, 2)
    truth = rng.normal(0, 200, (len(truth_frames), 6, 3)) + [0, 0, 500]
    true_centres = rng.normal(0, 2000, (8, 3))
    s, R, t = 0.8, Rotation.from_rotvec([0.3, -1.1, 0.4]).as_matrix(), np.array([100.0, -40.0, 900.0])
    return truth_frames, truth, true_centres, (s, R, t)


def _to_calibrated(x, sim):
    s, R, t = sim
    return s * x @ R.T + t


def test_errors_after_alignment_are_the_added_offsets_in_true_mm():
    truth_frames, truth, true_centres, sim = _world()
    ref_frames = np.array([2, 3, 4, 10, 38, 40])  # 3 and 40 have no truth: skipped
    pos = np.searchsorted(truth_frames, ref_frames[[0, 2, 3, 4]])
    offset = np.zeros((4, 6, 3))
    offset[..., 0] = np.arange(24).reshape(4, 6)  # the error of point k is k mm (true world)
    ref = np.full((len(ref_frames), 6, 3), np.nan)
    ref[[0, 2, 3, 4]] = _to_calibrated(truth[pos] + offset, sim)
    ref[2, 1] = np.nan  # a failed point is dropped
    joints = np.array([0, 1, 3, 5])
    e = reference_errors_mm(
        ref_frames, ref, truth_frames, truth, _to_calibrated(true_centres, sim), true_centres, joints
    )
    want = offset[..., 0][:, joints].ravel()
    want = np.delete(want, 4 + 1)  # frame 4's joint 1
    np.testing.assert_allclose(e, want, atol=1e-7)


def test_error_summary_matches_numpy_and_handles_empty():
    e = np.r_[np.arange(101.0), np.nan]
    s = error_summary_mm(e)
    assert s == {"median_mm": 50.0, "mean_mm": 50.0, "p95_mm": pytest.approx(95.0)}
    assert all(np.isnan(v) for v in error_summary_mm(np.array([np.nan])).values())


def test_worst_camera_and_worst_over_sessions():
    from mvbench.evaluate import worst_camera, worst_of

    err = {
        "focal_rel": np.array([0.001, 0.004, 0.002]),
        "rotation_deg": np.array([0.3, 0.1, 0.2]),
        "centre_mm": np.array([1.0, 2.5, 0.5]),
        "scale": np.float64(1.0),
    }
    w = worst_camera(err, 0.27)
    assert w == {"rms_px": 0.27, "focal_pct": pytest.approx(0.4), "rotation_deg": 0.3, "centre_mm": 2.5}
    rows = [w, {"rms_px": 0.31, "focal_pct": 0.1, "rotation_deg": 0.5, "centre_mm": 1.0, "session": "x"}]
    assert worst_of(rows, ("rms_px", "focal_pct", "rotation_deg", "centre_mm")) == pytest.approx(
        {"rms_px": 0.31, "focal_pct": 0.4, "rotation_deg": 0.5, "centre_mm": 2.5}
    )
