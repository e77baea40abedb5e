"""Pose2Sim projects as labs lay them out (issue 30): session → participant → trial, the session's
Config.toml two levels above the trial, a calibration folder named by the session (a Qualisys file in
it), videos per trial — imported with no options."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mvbench import Rig, read_rig, write_rig
from mvbench.cli import main
from mvbench.interop.pose2sim import find_trials, read_config, read_trial
from mvbench.keypoints import read_keypoints
from mvbench.synth.rig import ring_rig
from mvbench.video import VideoWriter

FRAMES = np.arange(6)


def _rig():
    """3 cameras 3 m away, their images 320x180 (a sixth of 1080p, as K)."""
    scale = np.diag([1 / 6, 1 / 6, 1.0])
    return Rig(
        [
            c.replace(name=f"cam_{i + 1:02d}", size=(320, 180), K=scale @ c.K, dist=np.zeros(5))
            for i, c in enumerate(ring_rig(3))
        ]
    )


def _world(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform([-300, -300, 0], [300, 300, 500], (len(FRAMES), 25, 3))


def _trial(folder: Path, rig: Rig, seed: int, video: bool = True):
    px = rig.project(_world(seed))
    for c in range(len(rig)):
        d = folder / "pose" / f"cam{c + 1:02d}_json"
        d.mkdir(parents=True)
        for t, f in enumerate(FRAMES):
            kp = np.column_stack([px[c, t], np.full(25, 0.9)]).ravel().tolist()
            (d / f"trial_{f:012d}_keypoints.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": kp}]})
            )
        if video:
            w, h = rig[c].size
            with VideoWriter(folder / "videos" / f"cam{c + 1:02d}.mp4", 30, codec="mp4v") as vw:
                for f in FRAMES:
                    vw.write(np.full((h, w), 40 * f % 255, np.uint8))
    return px


@pytest.fixture()
def project(tmp_path):
    """S00/{Config.toml, S00_Calibration/Calib.qca.txt, P00/{T00, T01}, P01/T00}; the trial T01
    overrides the pose model, P01 the frame rate."""
    rig = _rig()
    root = tmp_path / "S00"
    (root / "S00_Calibration").mkdir(parents=True)
    write_rig(rig, root / "S00_Calibration" / "Calib.qca.txt", format="qualisys")
    (root / "Config.toml").write_text(
        "[project]\nframe_rate = 30\nexclude_from_batch = ['T09_skip']\n[pose]\npose_model = 'BODY_25B'\n"
    )
    px = {}
    for part, trial in (("P00", "T00"), ("P00", "T01"), ("P01", "T00"), ("P01", "T09_skip")):
        px[part, trial] = _trial(root / part / trial, rig, seed=len(px), video=part == "P00")
    (root / "P00" / "T01" / "Config.toml").write_text("[pose]\npose_model = 'BODY_25'\n")
    (root / "P01" / "Config.toml").write_text("[project]\nframe_rate = 25\n")
    return root, rig, px


def test_settings_merge_down_the_folders_and_the_calibration_is_the_sessions(project):
    root, rig, _ = project
    cfg, files = read_config(root / "P01" / "T00")
    assert files == [root / "Config.toml", root / "P01" / "Config.toml"]
    assert cfg["project"]["frame_rate"] == 25 and cfg["pose"]["pose_model"] == "BODY_25B"
    t = read_trial(root / "P00" / "T01")
    assert t.calibration == root / "S00_Calibration" / "Calib.qca.txt" and t.project == root
    assert t.layout == "body25" and t.fps == 30.0 and t.participant == "P00"  # the trial's pose model
    assert list(t.videos) == rig.names and t.rule == "number"
    assert find_trials(root) == [
        root / "P00" / "T00",
        root / "P00" / "T01",
        root / "P01" / "T00",
    ]  # T09 excluded
    assert find_trials(root / "P00") == [root / "P00" / "T00", root / "P00" / "T01"]


def test_a_session_imports_every_trial_with_no_options(project, tmp_path, capsys):
    root, rig, px = project
    out = tmp_path / "cohort"
    assert main(["import", "pose2sim", str(root), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "3 trials" in printed and "videos: 3 of 3 copied" in printed
    for part, trial in (("P00", "T00"), ("P00", "T01"), ("P01", "T00")):
        rec = out / part / "S00" / trial
        for c, cam in enumerate(rig.names):
            kp = read_keypoints(rec / "keypoints" / "openpose" / f"{cam}.npz")
            assert kp.layout == ("body25" if trial == "T01" else "body25b")
            np.testing.assert_allclose(kp.keypoints[..., :2], px[part, trial][c], atol=1e-3)
    assert "fps = 25.0" in (out / "P01" / "S00" / "session.toml").read_text()
    # the Qualisys file converted once, into the cohort's mm calibration
    np.testing.assert_allclose(
        read_rig(out / "P00" / "S00" / "calibration.toml").project(np.zeros(3)),
        rig.project(np.zeros(3)),
        atol=1e-6,
    )
    for cam in rig.names:  # the trial's videos under the calibration's camera names, as overlays want them
        assert (out / "P00" / "S00" / "T00" / "videos" / f"{cam}.mp4").stat().st_size > 0
    assert not (out / "P01" / "S00" / "T00" / "videos").exists()
    assert main(["validate", str(out)]) == 0
    assert (
        main(
            [
                "overlay",
                str(out / "P00" / "S00" / "T00"),
                "--source",
                "openpose",
                "--frames",
                "0,3",
                "--tile-width",
                "160",
                "--out",
                str(tmp_path / "ov"),
            ]
        )
        == 0
    )
    assert len(list((tmp_path / "ov").glob("*.png"))) == 2


def test_where_the_layout_leaves_no_choice_it_says_what_to_pass(project, tmp_path, capsys):
    root, rig, _ = project
    (root / "Config.toml").write_text("[project]\nframe_rate = 30\n")  # no pose_model anywhere
    assert main(["import", "pose2sim", str(root / "P01" / "T00"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "no [pose] pose_model" in err and str(root / "Config.toml") in err and "--layout" in err
    (root / "S01_calib_old").mkdir()
    assert (
        main(
            [
                "import",
                "pose2sim",
                str(root / "P01" / "T00"),
                "--layout",
                "body25b",
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 2
    )
    assert "several calibration folders" in capsys.readouterr().err


def test_a_pose2sim_toml_beside_its_qualisys_source_is_used_with_a_note(project, tmp_path, capsys):
    root, rig, _ = project
    write_rig(rig, root / "S00_Calibration" / "Calib_qualisys.toml", format="pose2sim")
    t = read_trial(root / "P00" / "T00")
    assert t.calibration.name == "Calib_qualisys.toml"
    assert any("mvbench calibration compare" in n and "Calib.qca.txt" in n for n in t.notes)
