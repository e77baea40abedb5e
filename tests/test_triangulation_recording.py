"""mvbench.triangulation.recording: cameras onto one frame axis, the regular grid, the temporal
triangulation on it and the failure counts, against hand-built answers."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.triangulation import (
    Triangulation,
    camera_diagnostics,
    diagnostics_csv,
    failure_counts,
    on_grid,
    regular_grid,
    smooth_on_grid,
    stack_cameras,
    triangulate,
)


def _kp(frames, value, J=2, layout="coco17"):
    kp = np.zeros((len(frames), J, 3), np.float32)
    kp[..., 0] = value
    kp[..., 1] = np.asarray(frames)[:, None]
    kp[..., 2] = 0.9
    return KeypointSet(kp, np.asarray(frames, np.int64), layout)


def test_stack_cameras_aligns_on_the_union_of_frames():
    sets = {"b": _kp([0, 2, 4], 1.0), "a": _kp([2, 4, 6], 2.0)}
    kp, frames, layout = stack_cameras(sets, lambda n: f"{n}.npz")
    np.testing.assert_array_equal(frames, [0, 2, 4, 6])
    assert layout == "coco17" and kp.shape == (2, 4, 2, 3) and kp.dtype == np.float64
    assert np.isnan(kp[0, 3]).all() and np.isnan(kp[1, 0]).all()  # frame 6 not in "b", 0 not in "a"
    np.testing.assert_array_equal(kp[0, :3, :, 0], 1.0)  # the mapping's order: "b" first
    np.testing.assert_array_equal(kp[1, 1:, :, 1], [[2, 2], [4, 4], [6, 6]])


def test_stack_cameras_names_the_camera_with_another_layout():
    sets = {"a": _kp([0], 1.0), "b": _kp([0], 1.0, layout="halpe26")}
    with pytest.raises(InputError, match="layout halpe26 differs from coco17 of camera a") as e:
        stack_cameras(sets, lambda n: f"/x/{n}.npz")
    assert "b.npz" in str(e.value)


def test_regular_grid_steps_by_the_gcd_of_the_spacings():
    grid, pos, step = regular_grid(np.array([10, 16, 22, 34]))
    assert step == 6
    np.testing.assert_array_equal(grid, [10, 16, 22, 28, 34])
    np.testing.assert_array_equal(pos, [0, 1, 2, 4])
    grid, pos, step = regular_grid(np.array([7]))
    assert step == 1 and grid.tolist() == [7] and pos.tolist() == [0]
    kp = np.arange(2 * 4 * 1 * 3, dtype=float).reshape(2, 4, 1, 3)
    placed = on_grid(kp, np.array([10, 16, 22, 34]), np.array([10, 16, 22, 28, 34]))
    np.testing.assert_array_equal(placed[:, [0, 1, 2, 4]], kp)
    assert np.isnan(placed[:, 3]).all()


def _line_triangulation(frames, J=2, C=3):
    """Points moving on a straight line in frame number (the smoother reproduces a line exactly)."""
    f = np.asarray(frames, float)
    pts = np.stack([2.0 * f, -1.0 * f + 5, 0.5 * f], -1)[:, None, :] + 100.0 * np.arange(J)[None, :, None]
    T = len(frames)
    return Triangulation(
        points=pts,
        weights=np.ones((C, T, J)),
        confidence=np.ones((T, J)),
        n_cameras=np.full((T, J), C),
        n_failed=0,
    )


def test_smooth_on_grid_fills_a_short_gap_and_keeps_a_long_one():
    # frames every 5 at 30 fps (a 6 Hz grid): 45 is missing (filled), 100–120 missing (5 grid frames
    # = 0.83 s > max_gap_s 0.5 s: left NaN)
    frames = np.array([f for f in range(0, 200, 5) if f != 45 and not 100 <= f <= 120])
    out, grid = smooth_on_grid(_line_triangulation(frames), frames, fps=30.0, cutoff_hz=2.0, max_gap_s=0.5)
    np.testing.assert_array_equal(grid, np.arange(0, 200, 5))
    truth = _line_triangulation(grid).points
    gap = np.isin(grid, np.arange(100, 121, 5))
    np.testing.assert_allclose(out.points[~gap], truth[~gap], atol=1e-6)  # incl. the filled frame 45
    assert np.isnan(out.points[gap]).all() and out.n_failed == gap.sum() * 2
    missing = ~np.isin(grid, frames)
    assert (out.n_cameras[missing] == 0).all() and (out.n_cameras[~missing] == 3).all()
    assert (out.weights[:, missing] == 0).all() and np.isnan(out.confidence[missing]).all()
    np.testing.assert_array_equal(out.confidence[~missing], 1.0)


def test_failure_counts_leave_out_joints_never_detected():
    C, T, J = 3, 4, 3
    kp2d = np.ones((C, T, J, 3))
    kp2d[..., 2, 2] = 0.0  # joint 2: confidence 0 everywhere → never detected
    kp2d[0, 1, 1, :2] = np.nan  # a missing detection does not make joint 1 unseen
    pts = np.zeros((T, J, 3))
    pts[0, 0] = np.nan  # failed with 1 usable camera
    pts[2, 1] = np.nan  # failed with 3 usable cameras (degenerate)
    pts[:, 2] = np.nan  # never detected: not counted
    ncam = np.full((T, J), 3)
    ncam[0, 0], ncam[:, 2] = 1, 0
    tri = Triangulation(
        points=pts,
        weights=np.ones((C, T, J)),
        confidence=np.ones((T, J)),
        n_cameras=ncam,
        n_failed=int(np.isnan(pts[..., 0]).sum()),
    )
    cnt = failure_counts(kp2d, tri)
    assert (cnt.points, cnt.failed, cnt.too_few_cameras, cnt.degenerate) == (8, 2, 1, 1)
    assert (cnt.never_detected, cnt.joints) == (1, 3)


def test_diagnostics_csv_has_one_row_per_camera():
    from helpers import make_rig, observe

    rig = make_rig(3, seed=5, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(6).normal(0, 300, (5, 4, 3))
    kp = observe(rig, X, conf=0.9)
    diag = camera_diagnostics(rig, kp, triangulate(rig, kp), 0.5)
    rows = list(csv.reader(io.StringIO(diagnostics_csv(diag))))
    assert tuple(rows[0]) == diag.COLUMNS and [r[0] for r in rows[1:]] == list(rig.names)
    assert all(int(r[3]) == 20 for r in rows[1:])  # n_used: every detection of 5 frames × 4 joints
    assert all(abs(float(r[4])) < 1e-3 for r in rows[1:])  # noise-free: mean error ≈ 0 px
