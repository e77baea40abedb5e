"""The synthetic cohort: validity, ground truth consistency, determinism and the statistics of the
simulated detections and models."""

import numpy as np
import pytest

from mvbench import Rig, load_cohort, read_keypoints, read_rig
from mvbench.io import load_toml
from mvbench.camera import Camera, project_camera_frame
from mvbench.cli import main
from mvbench.cohort import validate_cohort
from mvbench.layouts import LAYOUTS
from mvbench.skeleton import BodyPose
from mvbench.synth import SynthConfig, load_ground_truth, sample_motion, visibility, write_cohort
from mvbench.synth.rig import look_at

TINY = dict(subjects=1, train_subjects=1, recordings_per_session=1, frames=30, cameras=3)


def _gt(rec):
    return load_ground_truth(rec.ground_truth_path)


def test_small_cohort_validates_and_has_the_layout(small_cohort):
    assert validate_cohort(small_cohort) == []
    root = small_cohort.path
    meta = load_toml(root / "cohort.toml")
    assert meta["heldout"] == ["infant01", "infant02"] and meta["train"] == ["train01", "train02"]
    assert meta["config"]["frames"] == 120 and meta["config"]["cameras"] == 4
    for s in small_cohort.sessions:
        assert read_rig(s.path / "calibration.toml") == read_rig(s.path / "calibration_true.toml")
        assert s.date is not None and s.fps == 30.0
        for rec in s.recordings:
            gt = _gt(rec)
            C, T = len(s.cameras), 120
            assert gt["keypoints_3d"].shape == (T, 308, 3) and gt["keypoints_3d"].dtype == np.float64
            assert gt["frame_index"].dtype == np.int64 and gt["frame_index"].tolist() == list(range(T))
            assert gt["root_R"].shape == (T, 3, 3) and gt["root_t"].shape == (T, 3)
            assert gt["joint_rotvec"].shape[0] == T and gt["log_scale"].shape == (11,)
            assert gt["expression"].shape == (T, 6)
            assert gt["cameras"].tolist() == s.cameras
            assert gt["visibility"].shape == (C, T, 308) and gt["visibility"].dtype == bool
            assert gt["sapiens_outlier"].shape == (C, T, 308) and gt["sapiens_outlier"].dtype == bool
            expected = ["sam3d-sim", "sapiens"] if s.role == "heldout" else ["sapiens"]
            assert rec.sources() == expected


@pytest.mark.parametrize(
    "form, atol", [("plain", 3e-4), ("packed", 3e-4 + 1 / 128)]
)  # float32; + the 1/64 px grid
def test_ground_truth_projects_onto_clean_detections(tmp_path, form, atol):
    cfg = SynthConfig(**TINY, noise_px=0.0, outlier_rate=0.0, drop_rate=0.0, seed=11, keypoint_form=form)
    c = write_cohort(tmp_path / "clean", cfg)
    for s in c.sessions:
        rig = read_rig(s.path / "calibration_true.toml")
        for rec in s.recordings:
            px = rig.project(_gt(rec)["keypoints_3d"])  # [C, T, 308, 2]
            for ci, cam in enumerate(s.cameras):
                kp = rec.load("sapiens", cam).keypoints
                assert np.isfinite(kp[..., :2]).all()
                np.testing.assert_allclose(kp[..., :2], px[ci], atol=atol, rtol=0)
                w, h = rig[cam].size
                inside = (
                    (px[ci, ..., 0] >= 0)
                    & (px[ci, ..., 0] <= w - 1)
                    & (px[ci, ..., 1] >= 0)
                    & (px[ci, ..., 1] <= h - 1)
                )
                assert inside.mean() > 0.99  # the infant is in view
                assert np.all(kp[..., 2][inside] > 0) and np.all(kp[..., 2][~inside] == 0)


def test_same_seed_same_arrays_other_seed_other_arrays(tmp_path):
    a = write_cohort(tmp_path / "a", SynthConfig(**TINY, seed=5))
    b = write_cohort(tmp_path / "b", SynthConfig(**TINY, seed=5))
    d = write_cohort(tmp_path / "d", SynthConfig(**TINY, seed=6))
    for ra, rb, rd in zip(a.recordings, b.recordings, d.recordings):
        for src in ra.sources():
            for cam in ra.session.cameras:
                ka, kb, kd = (r.load(src, cam) for r in (ra, rb, rd))
                assert ka.keypoints.tobytes() == kb.keypoints.tobytes()
                assert not np.array_equal(ka.keypoints, kd.keypoints, equal_nan=True)
                if ka.keypoints_3d is not None:
                    assert ka.keypoints_3d.tobytes() == kb.keypoints_3d.tobytes()
        ga, gb = _gt(ra), _gt(rb)
        assert all(np.array_equal(ga[k], gb[k]) for k in ga)
    assert (a.path / "infant01/s1/calibration.toml").read_text() == (
        b.path / "infant01/s1/calibration.toml"
    ).read_text()


def test_adding_subjects_keeps_existing_ones(tmp_path):
    a = write_cohort(tmp_path / "a", SynthConfig(**TINY, seed=2))
    b = write_cohort(tmp_path / "b", SynthConfig(**{**TINY, "subjects": 2}, seed=2))
    ka = a.subject("infant01").recordings[0].load("sapiens", "cam02").keypoints
    kb = b.subject("infant01").recordings[0].load("sapiens", "cam02").keypoints
    assert ka.tobytes() == kb.tobytes()


def test_sapiens_detection_statistics(small_cohort):
    cfg = SynthConfig()  # small_cohort uses the default noise model
    res, conf_vis, conf_occ, conf_out, out_err, dropped, nan_conf, n = [], [], [], [], [], 0, [], 0
    for s in small_cohort.sessions:
        if s.role != "heldout":
            continue
        rig = read_rig(s.path / "calibration_true.toml")
        for rec in s.recordings:
            gt = _gt(rec)
            px = rig.project(gt["keypoints_3d"])
            kp = np.stack([rec.load("sapiens", c).keypoints for c in s.cameras])
            vis, out = gt["visibility"], gt["sapiens_outlier"]
            ok = kp[..., 2] > 0
            err = np.linalg.norm(kp[..., :2] - px, axis=-1)
            res.append((kp[..., :2] - px)[vis & ~out & ok])
            conf_vis.append(kp[..., 2][vis & ~out & ok])
            conf_occ.append(kp[..., 2][~vis & ~out & ok])
            conf_out.append(kp[..., 2][out & ok])
            out_err.append(err[out & ok])
            dropped += np.sum(kp[..., 2] == 0)
            nan_conf.append(kp[..., 2][np.isnan(kp[..., 0])])
            n += ok.size
    res = np.concatenate(res)
    assert abs(res.std() - cfg.noise_px) < 0.1 * cfg.noise_px  # pixel noise as configured
    cv, co, cu = map(np.concatenate, (conf_vis, conf_occ, conf_out))
    assert 0.7 <= cv.min() and cv.max() <= 0.98 and 0.1 <= co.min() and co.max() <= 0.5
    assert 0.5 <= cu.min() and cu.max() <= 0.75
    assert abs(cu.size / n - cfg.outlier_rate) < 0.01  # the outlier rate, minus the few dropped
    assert np.median(np.concatenate(out_err)) > 20.0  # gross, not noise
    assert 0.02 < dropped / n < 0.06  # drops (+ the few out of view)
    assert np.all(np.concatenate(nan_conf) == 0)  # NaN coordinates carry confidence 0
    assert 0.05 < co.size / (co.size + cv.size) < 0.5  # some self-occlusion, not most


def test_bbox_holds_the_confident_keypoints(small_cohort):
    rec = small_cohort.recordings[0]
    kp = rec.load("sapiens", "cam01")
    ok = kp.keypoints[..., 2] > 0.3
    x, y = kp.keypoints[..., 0], kp.keypoints[..., 1]
    b = kp.bbox
    assert kp.bbox.shape == (120, 4)
    inside = (x >= b[:, None, 0]) & (x <= b[:, None, 2]) & (y >= b[:, None, 1]) & (y <= b[:, None, 3])
    assert inside[ok].all()


def test_simulated_model_is_self_consistent_and_biased(small_cohort):
    hits, total = 0, 0
    for subj in ("infant01", "infant02"):
        rec = small_cohort.subject(subj).earliest_recording
        rig = read_rig(rec.session.path / "calibration_true.toml")
        gt = _gt(rec)
        for ci, cam in enumerate(rec.session.cameras):
            m = rec.load("sam3d-sim", cam)
            assert m.layout == "mhr70" and m.keypoints_3d.shape == (120, 70, 3)
            # its 2D is the projection of its own 3D, up to a small 2D offset
            proj = project_camera_frame(m.keypoints_3d.astype(np.float64), rig[cam].K, rig[cam].dist)
            off = m.keypoints[..., :2] - proj
            assert np.abs(np.median(off, axis=(0, 1))).max() < 8 and off.std(axis=(0, 1)).max() < 3
            # its 3D is not the truth: biased after the best similarity alignment
            true_cam = rig[cam].world_to_camera(gt["keypoints_3d"][:, :70])
            err = _pa_error(m.keypoints_3d.astype(np.float64), true_cam)
            # seed 7 (this cohort): 14.0–15.6 mm over the 8 cameras; seeds 1–3: 12.4–17.1 mm
            assert 10.0 < err < 20.0
            ref = rec.load("sapiens", cam).keypoints[:, :70]
            mask = ref[..., 2] >= 0.3
            d = np.linalg.norm(ref[..., :2] - m.keypoints[..., :2], axis=-1)
            hits += np.sum((d < 10) & mask)
            total += mask.sum()
    # PCK@10 vs the reference, well below 1 like the study's models: seed 7 gives 0.271, seeds 1–3
    # 0.18–0.35 (the two infants' model biases dominate); the band is that spread plus ~0.03
    assert 0.15 < hits / total < 0.38


def _pa_error(pred, ref):
    """Mean per-joint error after a per-frame similarity (Umeyama) alignment, mm."""
    mp, mr = pred.mean(1, keepdims=True), ref.mean(1, keepdims=True)
    P, Q = pred - mp, ref - mr
    U, S, Vt = np.linalg.svd(np.einsum("tji,tjk->tik", P, Q))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones_like(S)
    D[:, -1] = d
    R = np.einsum("tij,tj,tjk->tik", U, D, Vt)  # P @ R ≈ Q
    s = np.sum(S * D, -1) / np.sum(P**2, axis=(1, 2))
    aligned = s[:, None, None] * P @ R + mr
    return float(np.mean(np.linalg.norm(aligned - ref, axis=-1)))


def test_motion_is_a_supine_infant_moving_smoothly():
    pose = sample_motion(np.random.default_rng(0), 300, 30.0)
    kp = pose.keypoints()
    assert np.all((pose.root_t[:, 2] > 60) & (pose.root_t[:, 2] < 82))  # pelvis above the mat
    box_mid = (kp[..., :2].min(axis=1) + kp[..., :2].max(axis=1)) / 2  # [T, 2]
    assert np.linalg.norm(box_mid.mean(0)) < 100  # centred near the origin
    assert np.percentile(kp[..., 2], 1) > -5 and kp[..., 2].max() < 450
    step = np.linalg.norm(np.diff(kp, axis=0), axis=-1)
    assert step.max() < 40  # smooth: < 40 mm per frame at 30 fps
    g = LAYOUTS["goliath308"].index
    for limb in ("left_wrist", "right_ankle"):
        assert np.ptp(kp[:, g[limb]], axis=0).max() > 60  # arms and legs move a lot
    assert np.ptp(pose.joint_rotvec[:, 4, 1]) > 0.3  # the head turns


def test_rig_geometry(small_cohort):
    rig = small_cohort.sessions[0].rig()
    for cam in rig:
        c = cam.center
        assert 1150 < np.linalg.norm(c) < 2100 and c[2] > 500  # on a tripod, above the mat
        # the optical axis passes close to the mat centre
        axis = cam.R[2]
        closest = c + axis * (-(c @ axis))
        assert np.linalg.norm(closest) < 150
        assert 1100 <= cam.K[0, 0] <= 1620 and -0.3 <= cam.dist[0] <= -0.1
        assert abs(cam.K[0, 2] - 959.5) < 30 and abs(cam.K[1, 2] - 539.5) < 20
    t = small_cohort.subject("train01").sessions[0].rig()
    t2 = small_cohort.subject("train02").sessions[0].rig()
    assert t.names == ["cam01"] and not np.allclose(t[0].center, t2[0].center)


def test_visibility_faces_and_torso_occlusion():
    T = 1
    pose = BodyPose(
        np.eye(3)[None], np.array([[0, 0, 70.0]]), np.zeros((T, 49, 3)), np.zeros(11), np.zeros((T, 6))
    )
    pos, rot = pose.joints()
    kp = pose.keypoints()
    g = LAYOUTS["goliath308"].index
    # move the left wrist under the chest (between the torso and the mat)
    chest = pos[0, 2]
    kp[0, g["left_wrist"]] = chest - np.array([0, 0, 85.0])
    K = np.array([[1200.0, 0, 960], [0, 1200, 540], [0, 0, 1]])

    def cam(name, center):
        R, t = look_at(center, (0, 0, 0), up=(0, 1, 0))
        return Camera(name, (1920, 1080), K, np.zeros(5), R, t)

    rig = Rig([cam("above", (0, 0, 1800.0)), cam("below", (0, 0, -1800.0))])
    vis = visibility(rig, pos, rot, kp, pose.log_scale)[:, 0]
    above, below = vis
    assert above[g["nose"]] and not below[g["nose"]]
    assert above[70:].mean() > 0.8 and below[70:].mean() < 0.2  # the face looks at the ceiling
    assert not above[g["left_wrist"]] and below[g["left_wrist"]]  # hidden behind the torso
    assert above[g["right_wrist"]] and above[g["neck"]]


def test_cli_synth_writes_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "cli"
    args = [
        "synth",
        str(out),
        "--subjects",
        "1",
        "--train-subjects",
        "1",
        "--recordings",
        "1",
        "--frames",
        "12",
        "--cameras",
        "2",
        "--seed",
        "4",
        "--no-board-videos",
    ]
    assert main(args) == 0
    c = load_cohort(out)
    assert validate_cohort(c) == [] and [s.name for s in c.subjects] == ["infant01", "train01"]
    assert read_keypoints(c.recordings[0].keypoint_path("sapiens", "cam02")).keypoints.shape == (12, 308, 3)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "--force" in err[0]
    assert main(args[:-1] + ["--subjects", "2", "--no-board-videos", "--force"]) == 0
    assert [s.name for s in load_cohort(out).subjects] == ["infant01", "infant02", "train01"]
    capsys.readouterr()
    assert main(["synth", str(tmp_path / "bad"), "--frames", "0", "--no-board-videos"]) == 2
    assert "frames" in capsys.readouterr().err


def test_help_lists_the_commands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "synth" in out and "validate" in out


@pytest.mark.slow
def _python_calls(fn) -> int:
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    return pstats.Stats(prof).total_calls


def _cpu_s() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def test_default_cohort_is_fast(tmp_path):
    """Work done, not wall seconds (which a loaded machine stretches at will): the Python calls made
    are the same for 4× the frames (everything per frame, joint and camera is array work), and the
    default cohort costs this process < 30 CPU seconds (~3.5 s measured; CPU time moves little with
    the machine's load, unlike wall time)."""
    write_cohort(
        tmp_path / "warm", SynthConfig(subjects=1, train_subjects=1, frames=5)
    )  # imports, first calls
    small, large = (
        _python_calls(
            lambda f=f: write_cohort(tmp_path / f"f{f}", SynthConfig(subjects=1, train_subjects=1, frames=f))
        )
        for f in (8, 32)
    )
    assert large <= small * 1.01 + 50, (small, large)
    c0 = _cpu_s()
    c = write_cohort(tmp_path / "default", SynthConfig(subjects=2, train_subjects=2))
    assert len(c.recordings) == 8
    assert _cpu_s() - c0 < 30  # 2 + 2 infants × 2 × 600 frames × 8 cameras


def test_cli_synth_renders_board_videos_per_heldout_session(tmp_path):
    import cv2

    out = tmp_path / "bv"
    assert (
        main(
            [
                "synth",
                str(out),
                "--subjects",
                "1",
                "--train-subjects",
                "1",
                "--recordings",
                "1",
                "--frames",
                "5",
                "--cameras",
                "2",
                "--board-frames",
                "3",
            ]
        )
        == 0
    )
    for cam in ("cam01", "cam02"):
        video = cv2.VideoCapture(str(out / "infant01" / "s1" / "calibration" / f"{cam}.mp4"))
        assert video.get(cv2.CAP_PROP_FRAME_COUNT) == 3 and video.get(cv2.CAP_PROP_FRAME_WIDTH) == 1920
        video.release()
    assert not (out / "train01" / "s1" / "calibration").exists()  # training sessions have none


def test_ground_truth_file_holds_no_world_keypoints_and_the_reader_recomputes_them(tmp_path):
    from mvbench.errors import InputError

    c = write_cohort(tmp_path / "c", SynthConfig(**TINY, seed=3))
    rec = c.recordings[0]
    with np.load(rec.ground_truth_path) as z:
        stored = {k: z[k] for k in z.files}
    assert "keypoints_3d" not in stored
    gt = load_ground_truth(rec.ground_truth_path)
    pose = BodyPose(**{k: stored[k] for k in ("root_R", "root_t", "joint_rotvec", "log_scale", "expression")})
    from mvbench.skeleton import keypoints_world

    pos, rot = pose.joints()
    assert np.array_equal(gt["keypoints_3d"], keypoints_world(pos, rot, pose.log_scale, pose.expression))
    old = dict(stored, keypoints_3d=gt["keypoints_3d"] + 1.0)  # a file of the earlier form: read as stored
    np.savez(tmp_path / "old.npz", **old)
    assert np.array_equal(load_ground_truth(tmp_path / "old.npz")["keypoints_3d"], gt["keypoints_3d"] + 1.0)
    np.savez(tmp_path / "bad.npz", **{k: v for k, v in stored.items() if k != "root_t"})
    with pytest.raises(InputError, match="root_t"):
        load_ground_truth(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="not found"):
        load_ground_truth(tmp_path / "missing.npz")
