"""Layouts as data: the shipped TOML files, user layouts (entry points, a cohort's layouts/ folder),
named sets resolving by name, and OpenPose-JSON details (parts, rtmlib style, clipping, errors)."""

import json
import sys

import numpy as np
import pytest

from mvbench import write_rig
from mvbench.errors import InputError
from mvbench.layouts import (
    BUILTIN,
    LAYOUTS,
    Layout,
    get_layout,
    joint_set,
    layout_from_dict,
    missing_joints,
    read_layout,
)
from mvbench.synth import load_ground_truth


def test_shipped_layouts_official_orders():
    # the shipped seven are always there (a test that imported a project before may have added more)
    shipped = ["body25", "body25b", "coco17", "coco_wholebody133", "goliath308", "halpe26", "mhr70"]
    assert sorted(BUILTIN) == shipped and set(shipped) <= set(LAYOUTS)
    b25, b25b, h26, cw = (get_layout(n) for n in ("body25", "body25b", "halpe26", "coco_wholebody133"))
    assert (len(b25), len(b25b), len(h26), len(cw)) == (25, 25, 26, 133)
    # OpenPose BODY_25: 1 Neck, 8 MidHip, 4 RWrist, 7 LWrist, 24 RHeel
    assert [b25.markers[i] for i in (1, 8, 4, 7, 24)] == ["Neck", "MidHip", "RWrist", "LWrist", "RHeel"]
    # BODY_25B: COCO order first, 17 neck (OpenPose's UpperNeck), 18 head top
    assert b25b.keypoints[:17] == get_layout("coco17").keypoints
    assert b25b.keypoints[17:19] == ("neck", "head_top") and b25b.lookup["upperneck"] == 17
    # HALPE_26: 17 Head, 18 Neck, 19 Hip, 24/25 heels
    assert [h26.markers[i] for i in (17, 18, 19, 24, 25)] == ["Head", "Neck", "Hip", "LHeel", "RHeel"]
    # COCO-WholeBody: 17–22 feet, 23–90 face, 91 left hand root, 112 right hand root, 132 right pinky tip
    assert cw.keypoints[17] == "left_big_toe" and cw.markers[23] == "face-0" and cw.markers[90] == "face-67"
    assert cw.markers[91] == "left_hand_root" and cw.markers[112] == "right_hand_root"
    assert cw.markers[132] == "right_pinky_finger4" and cw.keypoints[132] == "right_pinky_finger4"
    assert joint_set("face", cw).tolist() == list(range(23, 91))
    assert joint_set("nonfacial", cw).size == 133 - 68


def test_named_sets_resolve_by_name_or_say_what_is_missing():
    for name in ("body25", "body25b", "halpe26"):
        idx = joint_set("core11", name, strict=True)
        assert [get_layout(name).keypoints[i] for i in idx][0] == "neck"
    assert joint_set("core13", "body25").tolist() == [1, 5, 2, 6, 3, 7, 4, 13, 10, 14, 11, 12, 9]
    assert missing_joints("core11", "coco17") == ["neck"]
    assert missing_joints("core11", "body25b", "goliath308") == []
    assert missing_joints("core11", "goliath308", "coco_wholebody133") == ["neck"]


def test_pa_mpjpe_set_a_layout_lacks_is_not_scored_and_said(small_cohort):
    """A COCO-17 model with 3D: core11 needs the neck, which COCO-17 lacks → not scored, one line."""
    from mvbench.evaluate.score import ModelOutput, score_recording
    from mvbench.layouts import convert

    rec = next(r for r in small_cohort.recordings if r.session.role == "heldout")
    rig = rec.session.rig()
    world = load_ground_truth(rec.ground_truth_path)["keypoints_3d"][:4]
    w17 = convert(world, "goliath308", "coco17")
    px = rig.project(w17)
    kp2d = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
    sums, extra = score_recording(
        rig, ModelOutput(kp2d, "coco17", rig.world_to_camera(w17)), world, "goliath308", None
    )
    assert sums["pa_mpjpe_core11_mm"] == (0.0, 0)
    assert extra["pa_unscored_core11"] == "pa_mpjpe_core11_mm not scored: layout coco17 has no neck"
    assert "pa_unscored_core13" in extra


def test_user_layout_toml_round_trip_and_errors(tmp_path):
    p = tmp_path / "mouse4.toml"
    p.write_text(
        'name = "mouse4"\nkeypoints = ["snout", "ear_l", "ear_r", "tail"]\nflip_pairs = [["ear_l", "ear_r"]]\n'
        '[groups]\nnonfacial = ["tail"]\nbody = {start = 0, stop = 4}\n'
    )
    lay = read_layout(p)
    assert lay.flip_permutation.tolist() == [0, 2, 1, 3]
    assert joint_set("nonfacial", lay).tolist() == [3] and joint_set("body", lay).tolist() == [0, 1, 2, 3]
    from mvbench.layouts import layout_to_toml

    (tmp_path / "again.toml").write_text(layout_to_toml(lay))
    assert read_layout(tmp_path / "again.toml") == lay
    with pytest.raises(InputError, match="flip_pairs name unknown"):
        layout_from_dict({"name": "x", "keypoints": ["a"], "flip_pairs": [["a", "b"]]}, tmp_path / "x.toml")
    with pytest.raises(InputError, match="duplicate"):
        layout_from_dict({"name": "x", "keypoints": ["a", "a"]})
    with pytest.raises(InputError, match="already defined differently"):
        from mvbench.layouts import register_layout

        register_layout(Layout("coco17", ("a", "b")))


def test_entry_point_layout(tmp_path, monkeypatch):
    """A package declaring ``[mvbench.layouts]`` entry points: a TOML path and a Layout object."""
    from mvbench import layouts

    (tmp_path / "toyplug.py").write_text(
        "from pathlib import Path\nfrom mvbench.layouts import Layout\n"
        "TOML = Path(__file__).with_name('toy3.toml')\n"
        "def more():\n    return [Layout('toy2', ('left_a', 'right_a'))]\n"
    )
    (tmp_path / "toy3.toml").write_text('name = "toy3"\nkeypoints = ["p", "q", "r"]\n')
    dist = tmp_path / "toyplug-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: toyplug\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[mvbench.layouts]\ntoy3 = toyplug:TOML\ntoy2 = toyplug:more\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(layouts.LAYOUTS, "_entry_points_loaded", False)
    try:
        assert "toy3" in LAYOUTS and len(LAYOUTS["toy3"]) == 3
        assert LAYOUTS["toy2"].flip_permutation.tolist() == [1, 0]
    finally:
        for n in ("toy2", "toy3"):
            layouts.LAYOUTS._layouts.pop(n, None)
        sys.modules.pop("toyplug", None)


def test_cohort_layout_folder_clash_is_one_line(tmp_path):
    from mvbench.layouts import use_cohort_layouts

    (tmp_path / "layouts").mkdir()
    (tmp_path / "layouts" / "mhr70.toml").write_text('name = "mhr70"\nkeypoints = ["a"]\n')
    with pytest.raises(InputError, match="already defined differently"):
        use_cohort_layouts(tmp_path)


# ---- OpenPose JSON details -------------------------------------------------------------------------


def test_frame_number_is_the_last_integer():
    from mvbench.interop import frame_number

    assert frame_number("cam01.0012.json") == 12
    assert frame_number("run2_000000000137_keypoints.json") == 137
    with pytest.raises(InputError, match="no frame number"):
        frame_number("keypoints.json")


def _person(**arrays):
    return {k: np.asarray(v, dtype=float).reshape(-1).tolist() for k, v in arrays.items()}


def test_openpose_parts_rtmlib_style_clipping_and_errors(tmp_path):
    from mvbench.interop import read_openpose_folder
    from mvbench.layouts import register_layout

    lay = register_layout(
        Layout(
            "b25hands",
            tuple(f"p{i}" for i in range(25 + 42)),
            openpose_parts=("pose", "hand_left", "hand_right"),
        )
    )
    rng = np.random.default_rng(0)
    pose, hl = rng.uniform(10, 500, (25, 3)), rng.uniform(10, 500, (21, 3))
    pose[:, 2] = 0.8
    hl[:, 2] = 1.4  # above 1: clipped and counted
    d = tmp_path / "cam"
    d.mkdir()
    (d / "f_0.json").write_text(
        json.dumps({"people": [_person(pose_keypoints_2d=pose, hand_left_keypoints_2d=hl)]})
    )
    (d / "f_5.json").write_text(json.dumps({"people": [{}]}))  # `{}` only: a frame with nothing
    kp, stats = read_openpose_folder(d, lay)
    from mvbench import layouts

    layouts.LAYOUTS._layouts.pop("b25hands")
    assert kp.frame_index.tolist() == [0, 5] and stats.empty_frames == 1 and stats.clipped_confidences == 21
    np.testing.assert_allclose(kp.keypoints[0, :25], pose, rtol=1e-6)
    np.testing.assert_allclose(kp.keypoints[0, 25:46, 2], 1.0)
    assert np.isnan(kp.keypoints[0, 46:, :2]).all()  # no right hand in the file: missing
    assert np.isnan(kp.keypoints[1, :, :2]).all()

    # rtmlib / mmpose style person: keypoints [[x, y]] and keypoint_scores
    r = tmp_path / "rtm"
    r.mkdir()
    xy = rng.uniform(0, 100, (26, 2))
    sc = np.linspace(0.0, 1.0, 26)
    (r / "0001.json").write_text(
        json.dumps({"people": [{"keypoints": xy.tolist(), "keypoint_scores": sc.tolist()}]})
    )
    kp, _ = read_openpose_folder(r, "halpe26")
    assert np.isnan(kp.keypoints[0, 0, :2]).all() and kp.keypoints[0, 0, 2] == 0  # score 0 → missing
    np.testing.assert_allclose(kp.keypoints[0, 1:, :2], xy[1:], rtol=1e-6)

    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x_1.json").write_text(json.dumps({"people": [_person(pose_keypoints_2d=np.zeros((17, 3)))]}))
    with pytest.raises(InputError, match="wrong --layout"):
        read_openpose_folder(bad, "body25")
    (bad / "x_1.json").write_text("{not json")
    with pytest.raises(InputError, match="unreadable JSON"):
        read_openpose_folder(bad, "body25")


def test_match_cameras_rules():
    from mvbench.interop import match_cameras

    assert match_cameras(["cam1_json", "cam2_json", "cam10_json"], ["cam_01", "cam_02", "cam_10"]) == (
        {"cam1_json": "cam_01", "cam2_json": "cam_02", "cam10_json": "cam_10"},
        "number",
    )
    assert match_cameras(["left", "right"], ["A", "B"])[1] == "order"
    assert match_cameras(["A", "B"], ["B", "A"]) == ({"A": "A", "B": "B"}, "name")
    with pytest.raises(InputError, match="cannot match"):
        match_cameras(["a", "b", "c"], ["x", "y"])


# ---- fixes ----------------------------------------------------------------------------------------


def test_forced_calibration_format_contradicting_content_is_an_error(tmp_path):
    from mvbench.calibfiles import read_rig
    from mvbench.synth.rig import ring_rig

    rig = ring_rig(3, dist=(-0.2, 0.05, 0.001, -0.001))
    p = tmp_path / "Calib.toml"
    write_rig(rig, p, format="pose2sim")
    np.testing.assert_allclose(read_rig(p).t, rig.t, atol=1e-9)  # auto: metres → mm
    np.testing.assert_allclose(read_rig(p, format="pose2sim").t, rig.t, atol=1e-9)
    with pytest.raises(InputError, match="content is pose2sim's"):
        read_rig(p, format="anipose")
    q = tmp_path / "calibration.toml"
    write_rig(rig, q)
    with pytest.raises(InputError, match="content is anipose's"):
        read_rig(q, format="pose2sim")


def test_validate_warns_on_image_size_and_out_of_image_detections(tmp_path, capsys):
    import cv2

    from mvbench.cli import main
    from mvbench.interop import ImportTarget, write_imported
    from mvbench.keypoints import KeypointSet
    from mvbench.synth.rig import ring_rig

    rig = ring_rig(2, image_size=(320, 240))
    kp = np.full((3, 17, 3), np.nan, dtype=np.float32)
    kp[..., 2] = 0
    kp[:, :5] = [100.0, 100.0, 0.9]
    kp[1, 0] = [400.0, 100.0, 0.9]  # x beyond 320 px
    kp[2, 1] = [-3.0, 50.0, 0.9]
    sets = {c: KeypointSet(kp, np.arange(3), "coco17") for c in rig.names}
    rec = write_imported(ImportTarget(tmp_path, "op", 30), "s", "sess", "r1", rig, sets)
    (rec / "videos").mkdir()
    vw = cv2.VideoWriter(
        str(rec / "videos" / f"{rig.names[0]}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, (320, 248)
    )
    for _ in range(2):
        vw.write(np.zeros((248, 320, 3), np.uint8))
    vw.release()
    assert main(["validate", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert f"video is 320×248 but the calibration of camera {rig.names[0]} says 320×240" in err
    assert err.count("2 of 15 detections lie outside the 320×") == 2
