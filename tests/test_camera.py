"""Cameras and rigs: the lens model wired behind R, t, K; skew; shapes; Rodrigues vectors."""

import cv2
import numpy as np
import pytest

from helpers import random_pinhole
from mvbench import read_rig, write_rig
from mvbench.camera import (
    Camera,
    Rig,
    matrix_to_rodrigues,
    project_camera_frame,
    project_points,
    rodrigues_to_matrix,
)


def random_camera(rng, name="cam", n_dist=8, skew=0.0):
    """A camera with all distortion terms (k1 k2 p1 p2 k3 k4 k5 k6) that stays monotonic in view."""
    K, dist = random_pinhole(rng, n_dist, skew)
    rvec = rng.normal(0, 0.8, 3)
    t = rng.normal(0, 200, 3) + np.array([0, 0, 1500.0])
    return Camera(name, (1920, 1080), K, dist, rvec, t)


def points_in_view(rng, cam, n=500):
    """World points whose image lies inside the frame (normalised radius ≲ 0.9)."""
    xy = rng.uniform(-0.8, 0.8, (n, 2)) * np.array([1.0, 0.55])
    z = rng.uniform(800, 2500, n)
    pc = np.concatenate([xy * z[:, None], z[:, None]], axis=1)
    return (pc - cam.t) @ cam.R  # R^T (pc - t)


@pytest.mark.parametrize("n_dist", [4, 5, 8])
def test_camera_wires_the_lens_model(n_dist):
    """Camera.project/undistort are mvbench.lens behind R, t and K (the lens itself is tested
    against OpenCV in test_lens.py): the same numbers, and undistortion inverts projection."""
    rng = np.random.default_rng(n_dist)
    cam = random_camera(rng, n_dist=n_dist)
    X = points_in_view(rng, cam)
    ours = cam.project(X)
    np.testing.assert_array_equal(ours, project_points(X, cam.K, cam.dist, cam.R, cam.t))
    pc = cam.world_to_camera(X)
    np.testing.assert_array_equal(ours, project_camera_frame(pc, cam.K, cam.dist))
    np.testing.assert_allclose(cam.undistort(ours), pc[:, :2] / pc[:, 2:], rtol=0, atol=1e-12)
    ref, _ = cv2.projectPoints(
        X.reshape(-1, 1, 3), cam.rvec, cam.t, cam.K, cam.dist
    )  # R, t as OpenCV reads them
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9, rtol=0)


def test_skew_is_honoured_both_ways():
    rng = np.random.default_rng(3)
    cam = random_camera(rng, skew=2.5)
    X = points_in_view(rng, cam, 50)
    pc = cam.world_to_camera(X)
    no_skew = cam.replace(K=cam.K * np.array([[1, 0, 1], [1, 1, 1], [1, 1, 1]]))
    # skew adds skew·y_distorted to u only
    yd = (no_skew.project(X)[:, 1] - cam.K[1, 2]) / cam.K[1, 1]
    np.testing.assert_allclose(cam.project(X)[:, 0] - no_skew.project(X)[:, 0], 2.5 * yd, atol=1e-9)
    np.testing.assert_allclose(cam.undistort(cam.project(X)), pc[:, :2] / pc[:, 2:], atol=1e-12)


def test_nan_in_nan_out_and_leading_shapes():
    rng = np.random.default_rng(4)
    cam = random_camera(rng)
    X = points_in_view(rng, cam, 24).reshape(2, 3, 4, 3)
    X[0, 1, 2] = np.nan
    px = cam.project(X)
    assert px.shape == (2, 3, 4, 2)
    assert np.isnan(px[0, 1, 2]).all() and np.isfinite(np.delete(px.reshape(-1, 2), 6, axis=0)).all()
    und = cam.undistort(px)
    assert np.isnan(und[0, 1, 2]).all() and np.isfinite(np.delete(und.reshape(-1, 2), 6, axis=0)).all()


def test_rig_project_stacks_cameras_in_order():
    rng = np.random.default_rng(5)
    rig = Rig([random_camera(rng, f"c{i}") for i in range(3)])
    X = points_in_view(rng, rig[0], 10).reshape(5, 2, 3)
    px = rig.project(X)
    assert px.shape == (3, 5, 2, 2)
    for i, cam in enumerate(rig):
        np.testing.assert_array_equal(px[i], cam.project(X))
    assert rig.names == ["c0", "c1", "c2"] and rig["c1"] is rig.cameras[1]
    assert rig.dist.shape == (3, 8) and rig.P.shape == (3, 3, 4)


def test_rodrigues_matches_opencv():
    rng = np.random.default_rng(6)
    rv = rng.normal(0, 1.2, (20, 3))
    R = rodrigues_to_matrix(rv)
    for i in range(20):
        np.testing.assert_allclose(R[i], cv2.Rodrigues(rv[i])[0], atol=1e-12)
    for i in range(20):
        np.testing.assert_allclose(matrix_to_rodrigues(R[i]), cv2.Rodrigues(R[i])[0].ravel(), atol=1e-9)
    np.testing.assert_allclose(rodrigues_to_matrix(matrix_to_rodrigues(R)), R, atol=1e-12)
    np.testing.assert_allclose(rodrigues_to_matrix(np.zeros(3)), np.eye(3), atol=0)


def test_camera_rejects_bad_distortion():
    with pytest.raises(ValueError):
        Camera("x", (10, 10), np.eye(3), np.zeros(6), np.zeros(3), np.zeros(3))


# ---- a rig that cannot triangulate is refused where a session's calibration is read -------------------


def test_intrinsics_only_or_coincident_rig_is_refused_by_validate_and_triangulate(small_cohort, tmp_path):
    import shutil

    from faults_util import cli, error_lines

    sess = small_cohort.sessions[0]
    out = tmp_path / "cohort"
    shutil.copytree(sess.path, out / sess.subject / sess.name)
    calib = out / sess.subject / sess.name / sess.calibration
    rig = read_rig(calib)
    write_rig(Rig([c.replace(R=np.eye(3), t=np.zeros(3)) for c in rig]), calib)  # --intrinsics-only's file
    code, err = cli("validate", out)
    assert code == 2 and f"{calib}: every camera ({', '.join(rig.names)}) sits at the origin" in err
    code, err = cli("triangulate", out / sess.subject / sess.name, "--source", "sapiens")
    (line,) = error_lines(err)
    assert (
        code == 2
        and line.startswith(f"mvbench: error: {calib}: every camera")
        and "--intrinsics-only" in line
    )
    twin = [c if i != 1 else rig[0].replace(name=c.name) for i, c in enumerate(rig)]  # cam02 placed on cam01
    write_rig(Rig(twin), calib)
    code, err = cli("triangulate", out / sess.subject / sess.name, "--source", "sapiens")
    (line,) = error_lines(err)
    assert code == 2 and f"cameras {rig.names[0]} and {rig.names[1]} coincide" in line
    from mvbench import validation

    validation.check_rig_triangulable(
        Rig(rig.cameras[:1]), calib
    )  # one camera (intrinsics only): not refused
