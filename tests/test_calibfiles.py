"""Calibration files: anipose TOML round trip and order, Pose2Sim TOML import/export, OpenCV YAML."""

import numpy as np
import pytest

from mvbench import InputError, Rig
from mvbench.calibfiles import detect_format
from mvbench.camera import Camera
from mvbench.synth import jitter_rig, nominal_rig


def _rig(n=8, seed=0):
    return jitter_rig(nominal_rig(np.random.default_rng(seed), n), np.random.default_rng(seed + 1))


def _points(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-250, -250, 0], [250, 250, 250], (n, 3))


def test_toml_round_trip_is_exact(tmp_path):
    rig = _rig()
    rig.metadata["error"] = 0.21
    rig.save(tmp_path / "a.toml")
    back = Rig.load(tmp_path / "a.toml")
    assert back == rig  # K, dist, R, t, size and names bit-identical
    assert back.metadata["units"] == "mm" and back.metadata["error"] == 0.21
    back.save(tmp_path / "b.toml")
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()
    np.testing.assert_array_equal(back.project(_points()), rig.project(_points()))


def test_toml_from_matrix_rotations_round_trips_after_one_write(tmp_path):
    rng = np.random.default_rng(3)
    from scipy.spatial.transform import Rotation

    cams = [Camera(f"c{i}", (640, 480), np.diag([500.0, 500.0, 1.0]) + np.array([[0, 0, 320], [0, 0, 240], [0, 0, 0]]),
                   np.zeros(5), Rotation.random(random_state=i).as_matrix(), rng.normal(0, 100, 3)) for i in range(3)]
    rig = Rig(cams)
    rig.save(tmp_path / "a.toml")
    back = Rig.load(tmp_path / "a.toml")
    assert max(np.abs(a.R - b.R).max() for a, b in zip(rig, back)) < 1e-14
    back.save(tmp_path / "b.toml")
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()


def test_twelve_cameras_keep_their_order(tmp_path):
    rig = _rig(12)
    rig.save(tmp_path / "c.toml")
    text = (tmp_path / "c.toml").read_text()
    assert text.index("[cam_2]") < text.index("[cam_10]")
    # shuffle the sections in the file: the reader orders by the integer suffix, not as strings
    blocks = ["[" + b for b in text.split("\n[") if b]
    blocks[0] = blocks[0][1:]
    shuffled = "\n".join(sorted(blocks))  # string order: cam_0, cam_1, cam_10, cam_11, cam_2, ...
    (tmp_path / "s.toml").write_text(shuffled)
    back = Rig.load(tmp_path / "s.toml")
    assert back.names == [f"cam{i:02d}" for i in range(1, 13)]
    assert back == rig


def _pose2sim_text(rig):
    """A Pose2Sim calibration written by hand: camera-named sections, metres, 4 distortion terms."""
    out = []
    for cam in rig:
        K = cam.K.tolist()
        out.append(f"""[{cam.name}]
name = "{cam.name}"
size = [ {cam.size[0]}.0, {cam.size[1]}.0,]
matrix = [ [ {K[0][0]!r}, 0.0, {K[0][2]!r},], [ 0.0, {K[1][1]!r}, {K[1][2]!r},], [ 0.0, 0.0, 1.0,],]
distortions = [ {', '.join(repr(float(v)) for v in cam.dist[:4])},]
rotation = [ {', '.join(repr(float(v)) for v in cam.rvec)},]
translation = [ {', '.join(repr(float(v) / 1000.0) for v in cam.t)},]
fisheye = false
""")
    out.append("[metadata]\nadjusted = false\nerror = 0.0\n")
    return "\n".join(out)


def test_pose2sim_toml_imports_to_the_same_projection(tmp_path):
    rig = _rig(4)
    four = Rig([c.replace(dist=c.dist[:4]) for c in rig])  # Pose2Sim holds k1 k2 p1 p2 only
    path = tmp_path / "Calib_pose2sim.toml"
    path.write_text(_pose2sim_text(four))
    assert detect_format(path) == "pose2sim"
    back = Rig.load(path)
    assert back.names == four.names
    for a, b in zip(back, four):
        np.testing.assert_allclose(a.t, b.t, rtol=1e-12, atol=1e-9)  # metres → mm
    X = _points()
    np.testing.assert_allclose(back.project(X), four.project(X), atol=1e-6)


def test_pose2sim_export_round_trip_and_refuses_k3(tmp_path):
    four = Rig([c.replace(dist=c.dist[:4]) for c in _rig(3)])
    four.save(tmp_path / "p.toml", format="pose2sim")
    text = (tmp_path / "p.toml").read_text()
    assert "[cam01]" in text and "[cam_0]" not in text
    back = Rig.load(tmp_path / "p.toml")
    np.testing.assert_allclose(back.project(_points()), four.project(_points()), atol=1e-6)
    with pytest.raises(InputError, match="k3"):
        _rig(2).save(tmp_path / "q.toml", format="pose2sim")


def test_opencv_yaml_round_trip(tmp_path):
    rig = _rig(3)
    rig.save(tmp_path / "yml", format="opencv")
    assert (tmp_path / "yml" / "intri.yml").is_file() and (tmp_path / "yml" / "extri.yml").is_file()
    back = Rig.load(tmp_path / "yml")
    assert back.names == rig.names
    for a, b in zip(back, rig):
        assert a.size == b.size
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
        np.testing.assert_allclose(a.dist, b.dist, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_allclose(a.t, b.t, rtol=1e-12, atol=1e-9)
    back2 = Rig.load(tmp_path / "yml" / "intri.yml")
    np.testing.assert_allclose(back2.project(_points()), rig.project(_points()), atol=1e-6)


def test_bad_calibration_files_name_the_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        Rig.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[cam_0]\nname = 'a'\nmatrix = [[1,0,0],[0,1,0],[0,0,1]]\n")
    with pytest.raises(InputError) as exc:
        Rig.load(bad)
    assert exc.value.path == str(bad) and "lacks" in exc.value.problem
    garbage = tmp_path / "garbage.toml"
    garbage.write_text("this is = = not toml")
    with pytest.raises(InputError) as exc:
        Rig.load(garbage)
    assert exc.value.path == str(garbage)
