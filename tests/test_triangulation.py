"""Triangulation against ground truth and against a slow per-point reference of the published method."""

from __future__ import annotations

import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.triangulation import (
    read_triangulation,
    triangulate,
    write_triangulation,
)

from helpers import (
    add_outliers,
    err3d,
    make_rig,
    observe,
    reference_published,
    run_cli,
    triangulate_weighted,
    write_session,
)


@pytest.mark.parametrize("method,refine", [("dlt", False), ("robust", False), ("robust", True)])
def test_exact_recovery_noise_free_with_strong_distortion(method, refine):
    rig = make_rig(6)
    X = np.random.default_rng(3).normal(0, 400, (50, 7, 3))
    kp = observe(rig, X)
    # the distortion is strong: ignoring it would move corner points by tens of px
    K0 = rig.cameras[0]
    assert np.nanmax(np.abs(kp[0, ..., :2] - K0.replace(dist=np.zeros(5)).project(X))) > 20
    tri = triangulate(rig, kp, method=method, refine=refine)
    assert tri.points.shape == (50, 7, 3) and tri.weights.shape == (6, 50, 7)
    assert tri.confidence.shape == (50, 7) and tri.n_cameras.shape == (50, 7)
    assert tri.points.dtype == np.float64
    assert np.max(err3d(tri, X)) <= 1e-6
    assert tri.n_failed == 0 and np.all(tri.n_cameras == 6)
    np.testing.assert_allclose(tri.confidence, 1.0, atol=1e-9)


def test_error_falls_with_more_cameras():
    X = np.random.default_rng(4).normal(0, 300, (4000, 3))
    errs = []
    for C in (2, 4, 8):
        rig = make_rig(C, seed=5)
        tri = triangulate(rig, observe(rig, X, noise_px=1.0, seed=C))
        errs.append(np.mean(err3d(tri, X)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.6 * errs[0]


def test_outliers_rejected():
    rig = make_rig(8, seed=6)
    X = np.random.default_rng(7).normal(0, 300, (4000, 3))
    kp, out = add_outliers(observe(rig, X, noise_px=1.0))
    e_dlt = np.mean(err3d(triangulate(rig, kp, method="dlt"), X))
    e_pub = np.mean(err3d(triangulate(rig, kp, refine=False), X))
    e_rob = np.mean(err3d(triangulate(rig, kp, refine=True), X))
    e_oracle = np.mean(err3d(triangulate_weighted(rig, kp, (~out).astype(float)), X))
    assert e_rob < 0.2 * e_dlt
    assert e_pub < 0.5 * e_dlt
    assert e_rob <= 1.15 * e_oracle
    assert e_rob <= e_pub


def test_clean_data_robust_matches_dlt():
    rig = make_rig(8, seed=8)
    X = np.random.default_rng(9).normal(0, 300, (3000, 3))
    kp = observe(rig, X, noise_px=1.0)
    e_dlt = np.mean(err3d(triangulate(rig, kp, method="dlt"), X))
    e_pub = np.mean(err3d(triangulate(rig, kp), X))
    e_rob = np.mean(err3d(triangulate(rig, kp, refine=True), X))
    assert e_pub <= 1.05 * e_dlt and e_rob <= 1.05 * e_dlt


def test_nan_and_zero_confidence_detections_are_dropped():
    rig = make_rig(5, seed=10)
    X = np.random.default_rng(11).normal(0, 300, (200, 3))
    kp = observe(rig, X)
    kp[0, :50, :2] = np.nan  # missing coordinates
    kp[1, 50:100, 2] = 0.0  # confidence 0
    kp[2, 100:150, 2] = np.nan  # NaN confidence
    kp[3, 150:, 2] = 0.49  # below the gate
    kp[4, 150:, :2] += 500.0  # garbage coordinates that must be ignored by the gate …
    kp[4, 150:, 2] = 0.2  # … because their confidence is low
    for method in ("dlt", "robust"):
        tri = triangulate(rig, kp, method=method)
        assert np.max(err3d(tri, X)) <= 1e-6
        np.testing.assert_array_equal(tri.n_cameras[:150], 4)
        np.testing.assert_array_equal(tri.n_cameras[150:], 3)
        assert np.all(tri.weights[0, :50] == 0) and np.all(tri.weights[1, 50:100] == 0)
        assert np.all(tri.weights[3:, 150:] == 0)


def test_two_camera_and_one_camera_points():
    rig = make_rig(4, seed=12)
    X = np.random.default_rng(13).normal(0, 300, (30, 3))
    kp = observe(rig, X, conf=0.9)
    kp[2:, :10, 2] = 0.0  # points 0–9: two cameras
    kp[1:, 10:20, :2] = np.nan  # points 10–19: one camera
    kp[:, 20:25, 2] = 0.0  # points 20–24: none
    for method in ("dlt", "robust"):
        tri = triangulate(rig, kp, method=method)
        assert np.max(err3d(tri, X)[:10]) <= 1e-6
        assert np.all(np.isnan(tri.points[10:25]))
        assert np.all(np.isfinite(tri.points[25:]))
        assert tri.n_failed == 15
        np.testing.assert_array_equal(tri.n_cameras[:25], [2] * 10 + [1] * 10 + [0] * 5)
        assert np.all(tri.weights[:, 10:25] == 0) and np.all(np.isnan(tri.confidence[10:25]))
    np.testing.assert_allclose(triangulate(rig, kp, method="dlt").confidence[25:], 0.9)


def test_weighted_dlt_is_scale_invariant_and_survives_tiny_weights():
    rig = make_rig(4, seed=24)
    X = np.random.default_rng(25).normal(0, 300, (100, 3))
    kp = observe(rig, X, noise_px=1.0)
    w = np.random.default_rng(26).uniform(0.1, 1.0, (4, 100))
    a = triangulate_weighted(rig, kp, w).points
    b = triangulate_weighted(rig, kp, w * 1e-200).points  # w² would underflow to 0 unnormalised
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert np.mean(err3d(triangulate_weighted(rig, kp, w), X)) < 5.0


def test_a_camera_moved_in_place_is_not_served_from_the_kernel_rig_cache():
    """The kernels' view of a rig is cached by its cameras' bytes: the same cameras with one
    translation changed in place (the arrays are shared, not copied) must triangulate with the new
    pose, i.e. agree with a rig built afresh."""
    rig = make_rig(4, seed=27)
    X = np.random.default_rng(28).normal(0, 300, (50, 3))
    kp = observe(rig, X)
    before = triangulate(rig, kp).points
    np.testing.assert_allclose(before, X, atol=1e-6)
    rig.cameras[1].t[0] += 40.0  # in place
    moved = triangulate(rig, kp).points
    fresh = triangulate(
        type(rig)(
            [type(c)(c.name, c.size, c.K.copy(), c.dist.copy(), c.R.copy(), c.t.copy()) for c in rig.cameras]
        ),
        kp,
    ).points
    assert np.max(np.abs(moved - before)) > 1.0
    np.testing.assert_array_equal(moved, fresh)


def test_a_point_far_outside_a_cameras_view_is_failed_not_returned():
    """A point 30 mm in front of a camera and five times farther off-axis than it is deep (what
    two disagreeing views can give: its reprojection through a distortion polynomial runs to
    10⁶–10¹³ px) comes back NaN and counted; a point just outside the image border (1.1 against
    0.73 for the corner, normalised) is kept, as is a point in view."""
    from mvbench.camera import Camera, Rig
    from mvbench.synth.rig import look_at

    K = np.array([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]])
    cams = []
    for i, x in enumerate((-100.0, 100.0)):
        R, t = look_at(np.array([x, 0.0, -2000.0]), np.array([x, 0.0, 0.0]))
        cams.append(Camera(f"c{i}", (1280, 720), K, np.array([-0.2, 0.05, 0.0, 0.0, 0.0]), R, t))
    rig = Rig(cams, {"units": "mm"})
    c0 = rig.cameras[0]
    in_cam0 = np.array([[150.0, 0.0, 30.0], [1100.0, 0.0, 1000.0], [50.0, -40.0, 2000.0]])  # r = 5, 1.1, 0.03
    X = (in_cam0 - c0.t) @ c0.R  # world mm
    px = np.asarray(rig.project(X))
    kp = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], -1)
    for method in ("dlt", "robust"):
        tri = triangulate(rig, kp, method=method)
        assert np.isnan(tri.points[0]).all() and tri.n_failed == 1 and tri.n_cameras[0] == 2, method
        np.testing.assert_allclose(tri.points[1:], X[1:], atol=1e-6)


def test_single_camera_rig_gives_nan_not_exception():
    rig = make_rig(1, seed=14)
    tri = triangulate(rig, observe(rig, np.zeros((3, 3)) + 10.0))
    assert tri.n_failed == 3 and np.all(np.isnan(tri.points))


# ---- the published method, against its slow, obvious reference (helpers.reference_published) ----


def test_refine_false_matches_per_point_reference():
    rig = make_rig(6, seed=15)
    X = np.random.default_rng(16).normal(0, 300, (300, 3))
    kp, _ = add_outliers(observe(rig, X, noise_px=1.5), frac=0.15, seed=17)
    kp[0, :40, :2] = np.nan
    kp[1, 20:60, 2] = 0.1
    kp[2:, 290:, 2] = 0.0  # two-camera and one-camera points
    kp[1, 295:, 2] = 0.0
    ref_pts, ref_w = reference_published(rig, kp)
    tri = triangulate(rig, kp, refine=False)
    np.testing.assert_array_equal(np.isnan(tri.points), np.isnan(ref_pts))
    assert np.nanmax(np.abs(tri.points - ref_pts)) <= 0.1
    assert np.nanmax(np.abs(tri.weights[:, :295] - ref_w[:, :295])) <= 1e-3
    # the variant with moderate outliers lets σ = 150 mm through, yet the weights must still move
    assert np.nanmin(ref_w[ref_w > 0]) < 0.99


@pytest.mark.parametrize("C", [4, 8, 10])
def test_published_method_matches_per_point_svd_on_inconsistent_data(C):
    """Detections that disagree with the calibration (two cameras biased by 10–20 px, like a real
    rig's) plus missing and gated detections: the kernels against the per-point SVD reference
    (10 cameras: the per-camera medians' general path; up to 8 they sort in registers)."""
    rig = make_rig(C, seed=40 + C)
    X = np.random.default_rng(41).normal(0, 300, ({4: 400, 8: 250, 10: 100}[C], 3))
    kp = observe(rig, X, noise_px=2.0, seed=42, conf=0.9)
    kp[0, :, :2] += (-12.0, -1.0)  # the real trial's mean signed residuals
    kp[1, :, :2] += (-13.0, -10.0)
    kp, _ = add_outliers(kp, frac=0.05, seed=43)
    rng = np.random.default_rng(44)
    kp[..., :2][rng.random(kp.shape[:2]) < 0.1] = np.nan  # missing
    kp[..., 2][rng.random(kp.shape[:2]) < 0.1] = 0.3  # gated
    ref_pts, ref_w = reference_published(rig, kp)
    tri = triangulate(rig, kp)  # the default: the published method
    np.testing.assert_array_equal(np.isnan(tri.points), np.isnan(ref_pts))
    d = np.linalg.norm(tri.points - ref_pts, axis=-1)
    d = d[np.isfinite(d)]
    assert d.size > 0.9 * len(X)
    assert np.median(d) <= 0.05 and np.percentile(d, 99) <= 0.5
    # the inhomogeneous solve is a different estimator on such data: it must not pass for it
    e = np.linalg.norm(triangulate(rig, kp, solve="inhomogeneous").points - ref_pts, axis=-1)
    assert np.nanmedian(e) > 0.1


def test_refinement_reweights_in_pixels():
    rig = make_rig(8, seed=18)
    X = np.random.default_rng(19).normal(0, 300, (500, 3))
    kp = observe(rig, X, noise_px=0.5)
    kp[3, :, :2] += 40.0  # every detection of camera 3 is 40·√2 px off
    tri = triangulate(rig, kp, refine=True, sigma_px=10.0)
    assert np.all(tri.weights[3] < np.exp(-25))  # exp(−(56/10)²) ≈ 0
    assert np.all(tri.weights[[0, 1, 2, 4, 5, 6, 7]] > 0.9)
    assert np.mean(err3d(tri, X)) < 1.0


def test_accepts_any_leading_point_shape_and_rejects_wrong_camera_count():
    rig = make_rig(3, seed=20)
    X = np.random.default_rng(21).normal(0, 200, (2, 3, 4, 3))
    tri = triangulate(rig, observe(rig, X))
    assert tri.points.shape == (2, 3, 4, 3) and tri.weights.shape == (3, 2, 3, 4)
    with pytest.raises(ValueError):
        triangulate(rig, observe(rig, X)[:2])


def test_write_read_roundtrip_and_bad_file(tmp_path):
    rig = make_rig(3, seed=22)
    X = np.random.default_rng(23).normal(0, 200, (5, 4, 3))
    kp = observe(rig, X)
    kp[:2, 0, 0, 2] = 0
    tri = triangulate(rig, kp)
    p = tmp_path / "triangulated" / "sapiens.npz"
    write_triangulation(
        p,
        tri,
        np.arange(0, 50, 10),
        "coco17",
        rig.names,
        method="robust",
        sigma_mm=150.0,
        conf_gate=0.5,
        refine=True,
    )
    back, meta = read_triangulation(p)
    np.testing.assert_array_equal(back.points, tri.points)
    np.testing.assert_allclose(back.weights, tri.weights, rtol=1e-6)
    np.testing.assert_array_equal(back.n_cameras, tri.n_cameras)
    assert back.n_failed == tri.n_failed == 1
    assert meta["cameras"] == rig.names and meta["layout"] == "coco17" and meta["method"] == "robust"
    assert meta["refine"] is True and meta["sigma_mm"] == 150.0
    np.testing.assert_array_equal(meta["frame_index"], [0, 10, 20, 30, 40])
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        read_triangulation(bad)


# ---- CLI -------------------------------------------------------------------------------------


def test_cli_triangulates_recording_with_frames_missing_in_one_camera(tmp_path, capsys):
    rig = make_rig(4, seed=30, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(31).normal(0, 300, (12, 17, 3))
    frames = [np.arange(12), np.arange(12), np.arange(12), np.arange(0, 12, 2)]  # cam 4 lacks odd frames
    sess = write_session(tmp_path, rig, X, frames)
    assert (
        run_cli(["triangulate", str(sess / "rec01"), "--source", "sapiens", "--stride", "2", "--refine"]) == 0
    )
    assert "points/s" in capsys.readouterr().out
    tri, meta = read_triangulation(sess / "rec01" / "triangulated" / "sapiens.npz")
    np.testing.assert_array_equal(meta["frame_index"], np.arange(0, 60, 10))
    # keypoints were stored as float32 pixels: ~1e-4 px rounding → sub-0.1 mm
    assert np.max(np.abs(tri.points - X[::2])) < 0.1
    assert meta["cameras"] == rig.names and meta["refine"] is True
    assert meta["refine_iters"] == 2 and meta["sigma_px"].shape == (4,)  # adaptive: the floor on exact data
    assert "adaptive" in meta["settings"] and "stride 2" in meta["settings"]
    # other settings do not silently replace the file …
    assert run_cli(["triangulate", str(sess), "--source", "sapiens", "--method", "dlt"]) == 2
    assert "--force" in capsys.readouterr().err
    # … --force does: the session form, dlt, all frames: odd frames have 3 cameras
    assert run_cli(["triangulate", str(sess), "--source", "sapiens", "--method", "dlt", "--force"]) == 0
    tri, meta = read_triangulation(sess / "rec01" / "triangulated" / "sapiens.npz")
    assert len(meta["frame_index"]) == 12 and meta["method"] == "dlt" and meta["refine_iters"] == 0
    np.testing.assert_array_equal(tri.n_cameras[1::2], 3)
    np.testing.assert_array_equal(tri.weights[3, 1::2], 0)


@pytest.mark.parametrize("fault", ["missing", "corrupt", "layout"])
def test_cli_bad_input_names_the_file(tmp_path, capsys, fault):
    from mvbench.keypoints import KeypointSet, write_keypoints

    rig = make_rig(3, seed=32, dist=(0, 0, 0, 0, 0))
    sess = write_session(tmp_path, rig, np.random.default_rng(33).normal(0, 300, (4, 17, 3)))
    bad = sess / "rec01" / "keypoints" / "sapiens" / f"{rig.names[1]}.npz"
    if fault == "missing":
        bad.unlink()
    elif fault == "corrupt":
        bad.write_bytes(b"PK\x03\x04 truncated")
    else:
        write_keypoints(bad, KeypointSet(np.zeros((4, 70, 3), np.float32), np.arange(4) * 5, "mhr70"))
    assert run_cli(["triangulate", str(sess / "rec01"), "--source", "sapiens"]) == 2
    err = capsys.readouterr().err
    assert bad.name in err and len(err.strip().splitlines()) == 1
    assert not (sess / "rec01" / "triangulated" / "sapiens.npz").exists()


def test_cli_counts_never_detected_keypoints_apart_from_failures(tmp_path, capsys):
    rig = make_rig(3, seed=34, dist=(-0.1, 0.01, 0, 0, 0))
    X = np.random.default_rng(35).normal(0, 300, (5, 17, 3))
    X[:, 16] = np.nan  # a keypoint the source never fills
    sess = write_session(tmp_path, rig, X)
    assert run_cli(["triangulate", str(sess / "rec01"), "--source", "sapiens"]) == 0
    out = capsys.readouterr().out
    assert "80 points at" in out and "0 failed" in out
    assert "1 of 17 keypoints never detected by sapiens (not counted)" in out
    assert "recalibrating" not in out  # consistent noise-free detections: no camera flagged


def test_a_point_behind_its_cameras_is_failed_not_returned():
    """Two nearly parallel views whose detections diverge: the DLT's least-squares point lies
    behind both cameras, and projecting it would give errors of ~10⁶ px. It comes back NaN and
    counted (with its camera count kept: degenerate, not "< 2 cameras"); a consistent point of the
    same call is untouched."""
    from mvbench.camera import Camera, Rig
    from mvbench.synth.rig import look_at

    K = np.array([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]])
    cams = []
    for i, x in enumerate((-100.0, 100.0)):
        R, t = look_at(np.array([x, 0.0, -2000.0]), np.array([x, 0.0, 0.0]))
        cams.append(Camera(f"c{i}", (1280, 720), K, np.zeros(5), R, t))
    rig = Rig(cams, {"units": "mm"})
    X = np.array([[0.0, 0.0, 0.0], [0.0, 50.0, 100.0]])
    px = np.asarray(rig.project(X))  # [C, 2, 2]
    px[0, 0, 0] -= 80.0  # the first point's rays diverge: they "meet" behind the cameras
    px[1, 0, 0] += 80.0
    kp = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], -1)
    for method in ("dlt", "robust"):
        for solve in ("homogeneous", "inhomogeneous"):
            tri = triangulate(rig, kp, method=method, solve=solve)
            assert np.isnan(tri.points[0]).all() and tri.n_failed == 1, (method, solve)
            assert tri.n_cameras[0] == 2 and np.all(tri.weights[:, 0] == 0)
            np.testing.assert_allclose(tri.points[1], X[1], atol=1e-6)
    # every camera with a tiny weight (as the published weights give a point whose pair points all
    # disagree by > ~400 mm): the solve does not depend on the weights' scale, nor does the check
    for scale in (1e-6, 1e-3, 1.0):
        tri = triangulate_weighted(rig, kp, np.full((2, 2), scale))
        assert np.isnan(tri.points[0]).all() and tri.n_failed == 1, scale
        np.testing.assert_allclose(tri.points[1], X[1], atol=1e-6)
