"""Calibration files: anipose TOML round trip and order, Pose2Sim TOML import/export, OpenCV YAML."""

import numpy as np
import pytest

from mvbench import InputError, Rig, read_rig, write_rig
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
    write_rig(rig, tmp_path / "a.toml")
    back = read_rig(tmp_path / "a.toml")
    assert back == rig  # K, dist, R, t, size and names bit-identical
    assert back.metadata["units"] == "mm" and back.metadata["error"] == 0.21
    write_rig(back, tmp_path / "b.toml")
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()
    np.testing.assert_array_equal(back.project(_points()), rig.project(_points()))


def test_toml_from_matrix_rotations_round_trips_after_one_write(tmp_path):
    rng = np.random.default_rng(3)
    from scipy.spatial.transform import Rotation

    cams = [
        Camera(
            f"c{i}",
            (640, 480),
            np.diag([500.0, 500.0, 1.0]) + np.array([[0, 0, 320], [0, 0, 240], [0, 0, 0]]),
            np.zeros(5),
            Rotation.random(random_state=i).as_matrix(),
            rng.normal(0, 100, 3),
        )
        for i in range(3)
    ]
    rig = Rig(cams)
    write_rig(rig, tmp_path / "a.toml")
    back = read_rig(tmp_path / "a.toml")
    assert max(np.abs(a.R - b.R).max() for a, b in zip(rig, back)) < 1e-14
    write_rig(back, tmp_path / "b.toml")
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()


def test_twelve_cameras_keep_their_order(tmp_path):
    rig = _rig(12)
    write_rig(rig, tmp_path / "c.toml")
    text = (tmp_path / "c.toml").read_text()
    assert text.index("[cam_2]") < text.index("[cam_10]")
    # shuffle the sections in the file: the reader orders by the integer suffix, not as strings
    blocks = ["[" + b for b in text.split("\n[") if b]
    blocks[0] = blocks[0][1:]
    shuffled = "\n".join(sorted(blocks))  # string order: cam_0, cam_1, cam_10, cam_11, cam_2, ...
    (tmp_path / "s.toml").write_text(shuffled)
    back = read_rig(tmp_path / "s.toml")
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
distortions = [ {", ".join(repr(float(v)) for v in cam.dist[:4])},]
rotation = [ {", ".join(repr(float(v)) for v in cam.rvec)},]
translation = [ {", ".join(repr(float(v) / 1000.0) for v in cam.t)},]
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
    back = read_rig(path)
    assert back.names == four.names
    for a, b in zip(back, four):
        np.testing.assert_allclose(a.t, b.t, rtol=1e-12, atol=1e-9)  # metres → mm
    X = _points()
    np.testing.assert_allclose(back.project(X), four.project(X), atol=1e-6)


def test_pose2sim_export_round_trip_and_refuses_k3(tmp_path):
    four = Rig([c.replace(dist=c.dist[:4]) for c in _rig(3)])
    write_rig(four, tmp_path / "p.toml", format="pose2sim")
    text = (tmp_path / "p.toml").read_text()
    assert "[cam01]" in text and "[cam_0]" not in text
    back = read_rig(tmp_path / "p.toml")
    np.testing.assert_allclose(back.project(_points()), four.project(_points()), atol=1e-6)
    with pytest.raises(InputError, match="k3"):
        write_rig(_rig(2), tmp_path / "q.toml", format="pose2sim")


def test_opencv_yaml_round_trip(tmp_path):
    rig = _rig(3)
    write_rig(rig, tmp_path / "yml", format="opencv")
    assert (tmp_path / "yml" / "intri.yml").is_file() and (tmp_path / "yml" / "extri.yml").is_file()
    back = read_rig(tmp_path / "yml")
    assert back.names == rig.names
    for a, b in zip(back, rig):
        assert a.size == b.size
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
        np.testing.assert_allclose(a.dist, b.dist, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_allclose(a.t, b.t, rtol=1e-12, atol=1e-9)
    back2 = read_rig(tmp_path / "yml" / "intri.yml")
    np.testing.assert_allclose(back2.project(_points()), rig.project(_points()), atol=1e-6)


def test_bad_calibration_files_name_the_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_rig(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[cam_0]\nname = 'a'\nmatrix = [[1,0,0],[0,1,0],[0,0,1]]\n")
    with pytest.raises(InputError) as exc:
        read_rig(bad)
    assert exc.value.path == str(bad) and "lacks" in exc.value.problem
    garbage = tmp_path / "garbage.toml"
    garbage.write_text("this is = = not toml")
    with pytest.raises(InputError) as exc:
        read_rig(garbage)
    assert exc.value.path == str(garbage)


# ---- other tools' files, each written by hand from the format's description ------------------------


def _look_at_opencv(eye, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)):
    """World → camera rotation of an OpenCV camera at ``eye`` looking at ``target`` (rows: x right,
    y down, z forward, in world coordinates)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _qca(cams):
    """A .qca.txt as QTM exports it; ``cams``: (serial, model, window, K px, (k1 k2 k3 p1 p2), position mm,
    rows of the QTM rotation matrix)."""
    out = ['<?xml version="1.0" encoding="ASCII"?>\n<calibration source="test" type="regular">\n  <cameras>']
    for serial, model, (left, top, w, h), K, d, pos, M in cams:
        r = " ".join(f'r{i + 1}{j + 1}="{float(M[i][j])!r}"' for i in range(3) for j in range(3))
        fov = f'bottom="{top + h - 1}" left="{left}" right="{left + w - 1}" top="{top}"'
        out.append(f'''    <camera active="1" avg-residual="0.4" model="{model}" serial="{serial}" viewrotation="0">
      <fov_marker {fov}/>
      <fov_video {fov}/>
      <transform {r} x="{float(pos[0])!r}" y="{float(pos[1])!r}" z="{float(pos[2])!r}"/>
      <intrinsic centerPointU="{(K[0][2] + left) * 64!r}" centerPointV="{(K[1][2] + top) * 64!r}"
        focalLengthU="{K[0][0] * 64!r}" focalLengthV="{K[1][1] * 64!r}" radialDistortion1="{d[0]!r}"
        radialDistortion2="{d[1]!r}" radialDistortion3="{d[2]!r}" tangentalDistortion1="{d[3]!r}"
        tangentalDistortion2="{d[4]!r}" skew="0"/>
    </camera>''')
    out.append("  </cameras>\n</calibration>\n")
    return "\n".join(out)


def test_qualisys_qca_cameras_units_and_axes(tmp_path):
    """QTM: intrinsics in 1/64 px measured on the sensor (the video window's offset subtracted), the
    camera's position in mm, its frame y up and z backwards; marker-only cameras left out; natural order."""
    K = [[1500.0, 0.0, 950.0], [0.0, 1499.0, 530.0], [0.0, 0.0, 1.0]]
    eye = np.array([0.0, 0.0, 3000.0])  # above the origin, looking down; image x = world x
    M_down = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ]  # QTM axes: x right, y up (world y), z back (up)
    eye2 = np.array([2500.0, 0.0, 1500.0])
    R2 = _look_at_opencv(eye2)
    M2 = (np.diag([1.0, -1.0, -1.0]) @ R2).tolist()  # QTM's y and z are OpenCV's negated
    text = _qca(
        [
            (
                "cam10",
                "Miqus Video",
                (0, 0, 1920, 1080),
                K,
                (-0.1, 0.05, 0.001, 0.0005, -0.0002),
                eye,
                M_down,
            ),
            ("cam2", "Miqus Video", (64, 32, 1280, 720), K, (0, 0, 0, 0, 0), eye2, M2),
            ("marker1", "Miqus M3", (0, 0, 1824, 1088), K, (0, 0, 0, 0, 0), eye2, M2),
        ]
    )
    path = tmp_path / "Calib.qca.txt"
    path.write_text(text)
    assert detect_format(path) == "qualisys"
    rig = read_rig(path)
    assert rig.names == ["cam2", "cam10"] and rig.metadata["units"] == "mm"
    a, b = rig["cam10"], rig["cam2"]
    assert a.size == (1920, 1080) and b.size == (1280, 720)
    np.testing.assert_allclose(a.K, K)
    np.testing.assert_allclose(b.K, K)  # the window's (64, 32) offset taken off the sensor's centre
    np.testing.assert_allclose(
        a.dist, [-0.1, 0.05, 0.0005, -0.0002, 0.001]
    )  # k1 k2 p1 p2 k3, not divided by 64
    np.testing.assert_allclose(a.center, eye, atol=1e-9)
    np.testing.assert_allclose(b.center, eye2, atol=1e-9)
    # looking down from above: the origin at the principal point, +x to the right, +y (QTM's up) upwards
    o, x, y = a.pinhole().project(np.array([[0.0, 0, 0], [100.0, 0, 0], [0, 100.0, 0]]))
    np.testing.assert_allclose(o, [950.0, 530.0], atol=1e-9)
    assert x[0] > o[0] + 40 and abs(x[1] - o[1]) < 1e-6 and y[1] < o[1] - 40
    np.testing.assert_allclose(b.pinhole().project(np.zeros(3)), [950.0, 530.0], atol=1e-6)
    assert b.world_to_camera(np.zeros(3))[2] > 0  # in front
    write_rig(rig, tmp_path / "back.qca.txt", format="qualisys")  # written as well
    back = read_rig(tmp_path / "back.qca.txt")
    assert back.names == rig.names
    np.testing.assert_allclose(back.project(_points()), rig.project(_points()), atol=1e-6)


def _pose2sim_demo_calibration():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("Pose2Sim")  # located, not imported (its dependencies are heavy)
    folder = Path(spec.submodule_search_locations[0]) / "Demo" / "calibration" if spec else None
    if folder is None or not (folder / "Calib.qca.txt").is_file():
        pytest.skip("needs Pose2Sim's demo calibration: pip install --no-deps pose2sim==0.4.15")
    return folder


def test_pose2sim_demo_qca_reads_as_pose2sim_converted_it_but_for_the_lens(tmp_path):
    """Real data: the demo's Calib.qca.txt against Calib_qualisys.toml, Pose2Sim's own conversion of it:
    cameras, sizes, focal lengths, principal points and poses identical; the distortion terms 64x
    Pose2Sim's (its converter divides them by 64 like the focal lengths)."""
    folder = _pose2sim_demo_calibration()
    q, t = read_rig(folder / "Calib.qca.txt"), read_rig(folder / "Calib_qualisys.toml")
    assert q.names == t.names == ["cam_01", "cam_02", "cam_03", "cam_04"]
    for a, b in zip(q, t):
        assert a.size == b.size == (1088, 1920)
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
        np.testing.assert_allclose(a.R, b.R, atol=1e-7)
        np.testing.assert_allclose(a.t, b.t, atol=1e-3)  # mm
        np.testing.assert_allclose(a.dist[:4], 64 * b.dist[:4], rtol=1e-6)


def test_vicon_xcp_video_cameras_quaternion_and_lens(tmp_path):
    from scipy.spatial.transform import Rotation

    eye = np.array([1800.0, -2400.0, 1600.0])
    R = _look_at_opencv(eye)
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    cam = (
        '<Camera DEVICEID="{id}" TYPE="{type}" SENSOR_SIZE="1920 1080" PIXEL_ASPECT_RATIO="1.002" ISDV="{dv}">'
        '<KeyFrames><KeyFrame FOCAL_LENGTH="1650.5" PRINCIPAL_POINT="961.2 538.4" ORIENTATION="{q}" '
        'POSITION="{p}" VICON_RADIAL2="ViconThirdOrder 960 540 -0.12 0.04 0.0" WORLD_ERROR="0.2"/></KeyFrames>'
        "</Camera>"
    )
    q = " ".join(repr(float(v)) for v in (x, y, z, w))
    p = " ".join(repr(float(v)) for v in eye)
    text = (
        '<?xml version="1.0" encoding="UTF-8"?>\n<Cameras VERSION="1.0">'
        + cam.format(id="2107", type="VideoCamera", dv="1", q=q, p=p)
        + cam.format(id="2099", type="Vantage V5", dv="0", q=q, p=p)
        + "</Cameras>\n"
    )
    path = tmp_path / "session.xcp"
    path.write_text(text)
    assert detect_format(path) == "vicon"
    rig = read_rig(path)
    assert rig.names == ["2107"]  # the optical (marker) camera is left out
    c = rig[0]
    np.testing.assert_allclose(c.K, [[1650.5, 0, 961.2], [0, 1650.5 / 1.002, 538.4], [0, 0, 1]])
    np.testing.assert_allclose(c.dist, [-0.12, 0.04, 0, 0, 0])
    np.testing.assert_allclose(c.R, R, atol=1e-12)
    np.testing.assert_allclose(c.center, eye, atol=1e-9)
    np.testing.assert_allclose(c.pinhole().project(np.zeros(3)), [961.2, 538.4], atol=1e-6)
    with pytest.raises(InputError, match="not written"):
        write_rig(rig, tmp_path / "x.xcp", format="vicon")


def test_optitrack_mcal_utf16_opengl_camera(tmp_path):
    """Motive: UTF-16 XML, position in metres, OrientMatrix = camera → world of a camera looking along −z
    with y up: its columns are the camera's right, up and backward directions in the (y-up) world."""
    eye = np.array([2.0, 2.5, 3.0])  # metres, y up
    fwd = -eye / np.linalg.norm(eye)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    M = np.stack([right, up, -fwd], axis=1)  # columns: camera x, y, z in the world
    orient = " ".join(f'OrientMatrix{k}="{float(v)!r}"' for k, v in enumerate(M.ravel()))
    text = f'''<?xml version="1.0" encoding="UTF-16LE"?>
<calibrationProfile version="1"><Calibration><Cameras Count="1">
<Camera Serial="M21234"><Attributes ImagerPixelWidth="2048" ImagerPixelHeight="1088"/>
<Intrinsic LensCenterX="1000" LensCenterY="500" HorizontalFocalLength="1200" VerticalFocalLength="1200" k1="0.3"/>
<IntrinsicStandardCameraModel LensCenterX="1020.5" LensCenterY="541.5" HorizontalFocalLength="1210.0"
 VerticalFocalLength="1211.0" k1="-0.11" k2="0.03" k3="-0.004" TangentialX="0.001" TangentialY="-0.002"/>
<Extrinsic X="{float(eye[0])!r}" Y="{float(eye[1])!r}" Z="{float(eye[2])!r}" {orient}/>
</Camera></Cameras></Calibration></calibrationProfile>
'''
    path = tmp_path / "Cal.mcal"
    path.write_text(text, encoding="utf-16")
    assert detect_format(path) == "optitrack"
    c = read_rig(path)[0]
    assert c.name == "M21234" and c.size == (2048, 1088)
    np.testing.assert_allclose(
        c.dist, [-0.11, 0.03, 0.001, -0.002, -0.004]
    )  # the standard model, not <Intrinsic>
    np.testing.assert_allclose(c.center, 1000 * eye, atol=1e-9)
    o, r, u = c.pinhole().project(np.stack([np.zeros(3), 100 * right, 100 * up]))
    np.testing.assert_allclose(o, [1020.5, 541.5], atol=1e-6)  # looks at the origin
    assert r[0] > o[0] + 10 and u[1] < o[1] - 10  # the camera's right is image right, its up image up


def test_caliscope_camera_array(tmp_path, capsys):
    """caliscope: [cameras.N], rotation as a Rodrigues vector (or a 3x3 matrix in older files), metres;
    ignored cameras and cameras never posed left out, named cam_N as caliscope's anipose export names them."""
    rig = _rig(3)
    rows = []
    for i, cam in enumerate(rig):
        rot = cam.R.tolist() if i == 0 else cam.rvec.tolist()
        rows.append(
            f"[cameras.{i}]\ncam_id = {i}\nrotation_count = {i - 1}\nerror = 0.3\nexposure = -6\n"
            f"grid_count = 20\nignore = false\nsize = {list(cam.size)}\nmatrix = {cam.K.tolist()}\n"
            f"distortions = {cam.dist.tolist()}\ntranslation = {(cam.t / 1000).tolist()}\nrotation = {rot}\n"
        )
    rows.append(
        "[cameras.3]\ncam_id = 3\nsize = [1280, 720]\nmatrix = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], "
        "[0.0, 0.0, 1.0]]\ndistortions = [0.0, 0.0, 0.0, 0.0, 0.0]\nignore = false\n"
    )  # never posed
    rows.append(
        rows[1]
        .replace("[cameras.1]\ncam_id = 1", "[cameras.7]\ncam_id = 7")
        .replace("ignore = false", "ignore = true")
    )
    path = tmp_path / "camera_array.toml"
    path.write_text("\n".join(rows))
    assert detect_format(path) == "caliscope" and detect_format(tmp_path) == "caliscope"
    back = read_rig(path)
    assert back.names == ["cam_0", "cam_1", "cam_2"] and "cam_3 have no pose" in capsys.readouterr().err
    assert read_rig(tmp_path).names == back.names  # the folder holding camera_array.toml
    np.testing.assert_allclose(back.project(_points()), rig.project(_points()), atol=1e-6)
    write_rig(back, tmp_path / "out.toml", format="caliscope")
    again = read_rig(tmp_path / "out.toml")
    assert again.names == back.names
    np.testing.assert_allclose(again.project(_points()), rig.project(_points()), atol=1e-6)


def test_freemocap_calibration_is_millimetres(tmp_path):
    """FreeMoCap writes anipose sections without units, in mm; a rig of two cameras 60 mm apart would fit
    both mm and m, which an anipose file without units refuses, but FreeMoCap's metadata settles it."""
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    cams = [
        Camera(f"sesh_cam{i}", (1280, 720), K, np.zeros(5), np.eye(3), [60.0 * i, 0.0, 0.0]) for i in range(2)
    ]
    doc = {
        f"cam_{i}": {
            "name": c.name,
            "size": list(c.size),
            "matrix": c.K.tolist(),
            "distortions": c.dist.tolist(),
            "rotation": [0.0, 0.0, 0.0],
            "translation": c.t.tolist(),
        }
        for i, c in enumerate(cams)
    }
    import tomli_w

    plain = tmp_path / "anipose.toml"
    plain.write_text(tomli_w.dumps(dict(doc, metadata={"adjusted": False})))
    with pytest.raises(InputError, match="fit both mm and m"):
        read_rig(plain)
    fmc = tmp_path / "recording_camera_calibration.toml"
    fmc.write_text(
        tomli_w.dumps(
            dict(
                doc,
                metadata={
                    "charuco_square_size": 39.0,
                    "charuco_board_object": "5x3",
                    "date_time_calibrated": "2024-05-01T10:00:00",
                },
            )
        )
    )
    assert detect_format(fmc) == "freemocap"
    rig = read_rig(fmc)
    np.testing.assert_allclose(rig[1].center, [-60.0, 0, 0])


def test_a_file_in_the_wrong_format_is_named_by_what_it_is(tmp_path):
    import json

    from mvbench.keypoints import KeypointSet, write_keypoints

    (tmp_path / "000_keypoints.json").write_text(json.dumps({"version": 1.3, "people": []}))
    (tmp_path / "Config.toml").write_text("[project]\nframe_rate = 60\n[pose]\npose_model = 'BODY_25B'\n")
    write_keypoints(
        tmp_path / "cam01.npz", KeypointSet(np.zeros((2, 17, 3), np.float32), np.arange(2), "coco17")
    )
    for name, what in (
        ("000_keypoints.json", "an OpenPose keypoint JSON"),
        ("Config.toml", "Pose2Sim Config.toml"),
        ("cam01.npz", "NumPy .npz"),
    ):
        with pytest.raises(InputError, match=f"{what}.*not a calibration"):
            read_rig(tmp_path / name)
    write_rig(_rig(2), tmp_path / "c.qca.txt", format="qualisys")
    with pytest.raises(InputError, match="content is qualisys's"):
        read_rig(tmp_path / "c.qca.txt", format="anipose")


@pytest.mark.parametrize(
    "fmt", ["anipose", "anipose-no-units", "pose2sim", "freemocap", "caliscope", "qualisys"]
)
@pytest.mark.parametrize("forced", [False, True])
def test_read_rig_parses_the_file_once_and_checks_each_camera_once(tmp_path, monkeypatch, fmt, forced):
    """Format detection and the format's reader share one parsed document, and each camera section
    goes through the validation layer once (also with a forced format, which detection confirms)."""
    import xml.etree.ElementTree as ET

    import mvbench.validation
    from mvbench._toml import tomllib

    rig = _rig(4)
    path = tmp_path / {"qualisys": "c.qca.txt", "caliscope": "camera_array.toml"}.get(fmt, "c.toml")
    if fmt == "pose2sim":
        rig = Rig([c.replace(dist=c.dist[:4]) for c in rig])
    write_rig(rig, path, format={"anipose-no-units": "anipose"}.get(fmt, fmt))
    if fmt == "anipose-no-units":
        path.write_text(path.read_text().replace('units = "mm"\n', ""))
    elif fmt == "freemocap":
        path.write_text(path.read_text().replace("[metadata]\n", "[metadata]\ncharuco_square_size = 39.0\n"))
    assert detect_format(path) == fmt.removesuffix("-no-units")
    calls = {"parse": 0, "section": 0}

    def counted(real, what):
        def call(*args, **kwargs):
            calls[what] += 1
            return real(*args, **kwargs)

        return call

    for module, name in ((tomllib, "load"), (tomllib, "loads"), (ET, "parse"), (ET, "fromstring")):
        monkeypatch.setattr(module, name, counted(getattr(module, name), "parse"))
    monkeypatch.setattr(
        mvbench.validation,
        "check_camera_section",
        counted(mvbench.validation.check_camera_section, "section"),
    )
    back = read_rig(path, format=fmt.removesuffix("-no-units") if forced else None)
    assert len(back) == len(rig)
    np.testing.assert_allclose(back.project(_points()), rig.project(_points()), atol=1e-6)
    assert calls["parse"] == 1
    assert calls["section"] == (0 if fmt == "qualisys" else len(rig))
