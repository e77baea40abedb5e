"""``mvbench calibration compare``: two calibrations of one rig side by side (issue 30)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from calib.compare import compare_calibrations, lens_displacement
from mvbench import Rig, read_rig, write_rig
from mvbench.cli import main
from mvbench.synth import jitter_rig, nominal_rig


def _demo_calibration() -> Path:
    spec = importlib.util.find_spec("Pose2Sim")  # located, not imported (its dependencies are heavy)
    folder = Path(spec.submodule_search_locations[0]) / "Demo" / "calibration" if spec else None
    if folder is None or not (folder / "Calib.qca.txt").is_file():
        pytest.skip("needs Pose2Sim's demo calibration: pip install --no-deps pose2sim==0.4.15")
    return folder


def test_pose2sim_demo_toml_against_its_qca(tmp_path, capsys):
    """Real data: Pose2Sim's TOML of its demo is its own conversion of the Qualisys file, so focal
    lengths, principal points and poses agree exactly, but its lenses are 64 times too weak: 0.1 px of
    displacement at the image corners against 5–9 px in the Qualisys calibration."""
    folder = _demo_calibration()
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "calibration",
                "compare",
                str(folder / "Calib_qualisys.toml"),
                str(folder / "Calib.qca.txt"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "a Qualisys .qca.txt calibration" in text and "lens Δ max px" in text
    t = pd.read_csv(out / "comparison.csv").set_index("camera")
    assert list(t.index) == ["cam_01", "cam_02", "cam_03", "cam_04"]
    assert t.focal_diff_pct.abs().max() < 1e-9 and t.pp_diff_px.max() < 1e-9
    assert t.rotation_deg.max() < 1e-4 and t.centre_mm.max() < 1e-3
    np.testing.assert_allclose(t.lens_b_max_px, [9.01, 7.25, 6.69, 5.37], atol=0.01)
    assert t.lens_a_max_px.max() < 0.16  # the TOML's divided-by-64 lenses
    np.testing.assert_allclose(t.lens_diff_max_px, [8.86, 7.13, 6.58, 5.28], atol=0.01)
    assert (out / "lens_compare.png").stat().st_size > 10_000 and (out / "rig_compare.png").is_file()


def test_each_difference_is_found_where_it_was_made():
    """A rig against a copy moved as a whole (any similarity: another world) with one camera's
    principal point moved 20 px, another's focal 1 % longer, a third's k1 20 % stronger and a fourth moved
    15 mm: each number shows in its camera, and the lens displacement agrees with OpenCV's."""
    rig = jitter_rig(nominal_rig(np.random.default_rng(4), 6), np.random.default_rng(5))
    Rw = Rotation.from_euler("xyz", [20, -35, 70], degrees=True).as_matrix()
    tw = np.array([400.0, -900.0, 150.0])  # b's world: X_b = Rw X_a + tw
    cams = []
    for i, c in enumerate(rig):
        K, dist, centre = c.K.copy(), c.dist.copy(), c.center
        if i == 1:
            K[0, 2] += 12.0
            K[1, 2] -= 16.0
        if i == 2:
            K[:2, :2] *= 1.01
        if i == 3:
            dist[0] *= 1.2
        if i == 4:
            centre = centre + np.array([9.0, 12.0, 0.0])
        R = c.R @ Rw.T
        cams.append(c.replace(K=K, dist=dist, R=R, t=-R @ (Rw @ centre + tw)))
    b = Rig(cams)
    cmp = compare_calibrations(rig, b)
    t = cmp.table.set_index("camera")
    names = rig.names
    np.testing.assert_allclose(t.pp_diff_px[names[1]], 20.0, atol=1e-9)
    assert t.pp_diff_px.drop(names[1]).max() < 1e-9
    np.testing.assert_allclose(t.focal_diff_pct[names[2]], 1.0, atol=1e-9)
    assert t.focal_diff_pct.drop(names[2]).abs().max() < 1e-9
    assert t.lens_diff_max_px[names[3]] > 5  # (a new K moves the lens's pixels too, by less)
    assert t.lens_diff_max_px[[names[0], names[5]]].max() < 1e-9
    np.testing.assert_allclose(cmp.scale, 1.0, rtol=3e-3)  # the moved camera pulls it a little
    assert (
        t.centre_mm[names[4]] > 8 and t.centre_mm.drop(names[4]).max() < 5
    )  # the alignment spreads it a little
    assert t.rotation_deg.max() < 0.05
    # the displacement at an image corner from OpenCV's own undistortion
    c = rig[3]
    corner = np.array([[c.size[0] - 1.0, c.size[1] - 1.0]])
    ideal = cv2.undistortPoints(
        corner.reshape(1, 1, 2),
        c.K,
        c.dist,
        P=c.K,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12),
    ).reshape(1, 2)
    np.testing.assert_allclose(lens_displacement(c, corner), corner - ideal, atol=1e-4)


def test_reprojection_on_a_recording_tells_the_right_calibration(small_cohort, tmp_path, capsys):
    sess = small_cohort.sessions[0]
    rec = sess.recordings[0]
    rig = sess.rig()
    moved = Rig(
        [
            c.replace(K=c.K + np.array([[0, 0, 15.0], [0, 0, 0], [0, 0, 0]])) if i == 2 else c
            for i, c in enumerate(rig)
        ]
    )
    write_rig(moved, tmp_path / "moved.toml")
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "calibration",
                "compare",
                str(sess.calibration_path),
                str(tmp_path / "moved.toml"),
                "--recording",
                str(rec.path),
                "--source",
                "sapiens",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    t = pd.read_csv(out / "comparison.csv").set_index("camera")
    cam = rig.names[2]
    # the synthetic teacher's 2D carries errors of its own (~16-21 px mean): the moved camera stands out
    worse = t.reproj_b_px - t.reproj_a_px
    assert worse[cam] > 4.0 and worse.drop(cam).max() < worse[cam] / 2
    assert "reprojection: sapiens 2D" in capsys.readouterr().out


def test_two_sources_need_a_choice_and_unpaired_cameras_are_refused(small_cohort, tmp_path, capsys):
    sess = small_cohort.sessions[0]
    rec = sess.recordings[0]
    assert (
        main(
            [
                "calibration",
                "compare",
                str(sess.calibration_path),
                str(sess.calibration_path),
                "--recording",
                str(rec.path),
            ]
        )
        == 2
    )
    assert "choose one with --source" in capsys.readouterr().err
    rig = sess.rig()
    other = Rig([c.replace(name=f"side{i}") for i, c in enumerate(rig.cameras[:2])])
    write_rig(other, tmp_path / "two.toml")
    assert main(["calibration", "compare", str(sess.calibration_path), str(tmp_path / "two.toml")]) == 2
    assert "cannot match cameras" in capsys.readouterr().err


@pytest.mark.slow
def test_pose2sim_demo_board_calibration_against_qualisys():
    """Real data: the demo's intrinsics photos calibrated by mvbench against the Qualisys calibration of
    the same cameras: focal lengths within 0.5 %, principal points 16–42 px apart along x."""
    from calib import FrameSource, calibrate, detect_all, parse_board

    folder = _demo_calibration()
    sources = {f"cam_{i:02d}": str(folder / "intrinsics" / f"int_cam{i}_img") for i in range(1, 5)}
    board = parse_board("checkerboard:4x7:60")
    det = detect_all(board, {n: FrameSource(p) for n, p in sources.items()}, workers=2)
    rig, _ = calibrate(board, sources, detections=det, intrinsics_only=True)
    t = compare_calibrations(rig, read_rig(folder / "Calib.qca.txt")).table.set_index("camera")
    assert t.focal_diff_pct.abs().max() < 0.5
    dx = (t.cx_a - t.cx_b).abs()
    assert 15 < dx.min() and dx.max() < 43
    assert t.rotation_deg.isna().all()  # an intrinsics-only rig has no poses to compare
