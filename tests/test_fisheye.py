"""Fisheye cameras (issue 19): projection and undistortion against ``cv2.fisheye``, files, and the
pinhole view that lets pinhole-only code (triangulation) use them."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvbench import read_rig, write_rig
from mvbench.camera import Camera, Rig
from mvbench.lens import project_camera_frame
from mvbench.errors import InputError
from mvbench.synth.rig import look_at

DIST = np.array([0.05, -0.02, 0.004, -0.0007])


def _fisheye_camera(seed=0, name="fe"):
    rng = np.random.default_rng(seed)
    R, t = look_at(np.array([rng.uniform(-900, 900), rng.uniform(-900, 900), 1500.0]), np.zeros(3))
    K = np.array(
        [[620.0, 0.4, 640.0 + rng.uniform(-5, 5)], [0, 618.0, 400.0 + rng.uniform(-5, 5)], [0, 0, 1]]
    )
    return Camera(name, (1280, 800), K, DIST * rng.uniform(0.8, 1.2, 4), R, t, fisheye=True)


def _points(n=500, seed=1):
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(-1500, 1500, n), rng.uniform(-1500, 1500, n), rng.uniform(-300, 300, n)]
    )


def test_fisheye_camera_wires_the_lens_model():
    """A fisheye Camera is mvbench.lens's fisheye model behind R, t, K with skew (the model itself
    is tested against cv2.fisheye in test_lens.py), and its undistortion inverts its projection."""
    cam = _fisheye_camera(2)
    X = _points(seed=3)
    Xc = cam.world_to_camera(X)
    px = cam.project(X)
    np.testing.assert_array_equal(px, project_camera_frame(Xc, cam.K, cam.dist, fisheye=True))
    ref, _ = cv2.fisheye.projectPoints(
        X.reshape(-1, 1, 3), cam.rvec, cam.t, cam.K, cam.dist, alpha=cam.K[0, 1] / cam.K[0, 0]
    )
    np.testing.assert_allclose(px, ref.reshape(-1, 2), atol=1e-9)  # R, t and skew as OpenCV reads them
    np.testing.assert_allclose(cam.undistort(px), Xc[:, :2] / Xc[:, 2:3], atol=1e-12)
    assert np.all(np.isnan(cam.undistort(np.array([[np.nan, 3.0]]))))


def test_fisheye_round_trips_through_anipose_toml_and_refuses_other_formats(tmp_path):
    rig = Rig([_fisheye_camera(0, "a"), _fisheye_camera(1, "b")], {"units": "mm"})
    write_rig(rig, tmp_path / "c.toml")
    assert "fisheye = true" in (tmp_path / "c.toml").read_text()
    back = read_rig(tmp_path / "c.toml")
    assert all(c.fisheye for c in back)
    np.testing.assert_allclose(back.project(_points(20)), rig.project(_points(20)), atol=1e-9)
    for fmt in ("pose2sim", "opencv"):
        with pytest.raises(InputError, match="fisheye"):
            write_rig(rig, tmp_path / f"x_{fmt}.toml", format=fmt)
    with pytest.raises(InputError, match="fisheye"):
        rig.dist  # pinhole-only code can't silently misread the 4 fisheye terms


def test_pinhole_view_triangulates_a_fisheye_rig():
    """Undistorted pixels + the distortion-free rig give the exact 3D points through the
    (pinhole-only) triangulation: the hook fisheye rigs need."""
    from mvbench.triangulation import triangulate

    rig = Rig([_fisheye_camera(s, f"c{s}") for s in range(4)], {"units": "mm"})
    X = _points(200, seed=9) * 0.4
    px = rig.undistort_pixels(rig.project(X))  # [C, N, 2]
    kp = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], -1)
    out = triangulate(rig.pinhole(), kp, method="dlt")
    np.testing.assert_allclose(out.points, X, atol=1e-3)
    with pytest.raises(InputError, match="fisheye"):
        rig.dist  # pinhole-only code gets a clear error, never the 4 fisheye terms as k1 k2 p1 p2


def test_triangulate_takes_a_mixed_fisheye_and_pinhole_rig():
    """The triangulation undistorts fisheye cameras' detections itself: a rig of two fisheye and
    two pinhole (k1 = -0.2) cameras gives the exact points from the distorted pixels, by every
    method, and a fisheye camera's gross outlier is still caught by the robust method."""
    from mvbench.triangulation import triangulate

    pin = [
        _fisheye_camera(s, f"p{s}").replace(fisheye=False, dist=np.array([-0.2, 0.05, 0, 0, 0.0]))
        for s in (4, 5)
    ]
    rig = Rig([_fisheye_camera(s, f"c{s}") for s in range(2)] + pin, {"units": "mm"})
    X = _points(200, seed=9) * 0.4
    px = rig.project(X)
    kp = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], -1)
    for method in ("dlt", "robust"):
        out = triangulate(rig, kp, method=method)
        np.testing.assert_allclose(out.points, X, atol=1e-3)
    kp[0, :20, :2] += 80.0  # a fisheye camera's gross outliers
    out = triangulate(rig, kp, method="robust")
    assert np.abs(out.points[:20] - X[:20]).max() < 20.0
    assert out.weights[0, :20].max() < 0.5


def test_calibrate_a_fisheye_rig_end_to_end(tmp_path):
    """Board frames rendered through fisheye cameras (the renderer undistorts with the camera's
    own model), calibrated with ``distortion="fisheye"``: cv2.fisheye intrinsics, the bundle
    adjustment in the fisheye model, ``fisheye = true`` in the file."""
    from calib import calibrate, compare_rigs, parse_board
    from calib.detect import detect_images
    from calib.synthetic import render_board_images

    spec = "charuco:7x5:110:82:DICT_5X5_100"
    cams = []
    for i, az in enumerate(np.deg2rad([0, 100, 200])):
        eye = np.array([950 * np.cos(az), 950 * np.sin(az), 800.0])
        R, t = look_at(eye, np.zeros(3))
        K = np.array([[330.0 + 8 * i, 0, 400.0 + i], [0, 330.0 + 8 * i, 300.0 - i], [0, 0, 1]])
        cams.append(Camera(f"fe{i}", (800, 600), K, DIST * (1 + 0.1 * i), R, t, fisheye=True))
    truth = Rig(cams, {"units": "mm"})
    frames = render_board_images(truth, spec, n_frames=30, seed=3, extent_mm=(350.0, 250.0), max_tilt_deg=35)
    det = detect_images(parse_board(spec), {n: [im for im, _ in v] for n, v in frames.items()}, workers=1)
    assert det.seen.sum(1).min() >= 10
    est, rep = calibrate(spec, {n: n for n in truth.names}, detections=det, distortion="fisheye")
    assert rep.distortion == "fisheye" and all(c.fisheye and c.dist.size == 4 for c in est)
    err = compare_rigs(est, truth)
    # the board fills only the middle of these ~100° views, so the principal point (and with it
    # the rotation) is the weakest part: measured 0.4 % focal, 0.59° rotation, 1.2 mm centres
    assert err["focal_rel"].max() < 0.01 and err["rotation_deg"].max() < 1.0 and err["centre_mm"].max() < 3.0
    assert rep.rms_px < 0.6 and abs(err["scale"] - 1) < 0.002
    write_rig(est, tmp_path / "fe.toml")
    assert (tmp_path / "fe.toml").read_text().count("fisheye = true") == 3
