"""The synthetic cohort's caregiver: the caregiver-free cohort unchanged, both people in the
detections with their identities in the ground truth, the infant's own draws unchanged, the
caregiver's confidence, presence, reach and occlusion."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from faults_util import hashes
from mvbench import Rig, read_rig
from mvbench.camera import Camera
from mvbench.cli import main
from mvbench.cohort import load_cohort, validate_cohort
from mvbench.errors import InputError
from mvbench.io import load_toml
from mvbench.layouts import LAYOUTS
from mvbench.skeleton import BodyPose
from mvbench.synth import SynthConfig, caregiver_recordings, load_ground_truth, visibility, write_cohort
from mvbench.synth.caregiver import CAPSULES
from mvbench.synth.people import MAIN_KEYPOINTS, occluded_by_capsules
from mvbench.synth.recording import INFANT_MISS_RATE
from mvbench.synth.truth import POSE_KEYS
from mvbench.synth.rig import look_at

# the code just before the caregiver: a caregiver-free cohort must come out of both bit for bit
BEFORE_CAREGIVER = "136e39ad7f90e696e99b92c195f68ecc0f844fd6"
REPO = Path(__file__).resolve().parents[1]
COHORT = dict(
    subjects=2,
    train_subjects=1,
    recordings_per_session=1,
    frames=240,
    cameras=6,
    seed=21,
    keypoint_form="plain",
)
FRAMES = COHORT["frames"]
G = LAYOUTS["goliath308"].index
HAND = [i for n, i in G.items() if i < 70 and ("finger" in n or "thumb" in n or n.endswith("wrist"))]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """``(with, without)``: the same cohort with a caregiver in every held-out recording and without."""
    root = tmp_path_factory.mktemp("caregiver")
    return (
        write_cohort(root / "with", SynthConfig(**COHORT, caregiver=1.0)),
        write_cohort(root / "without", SynthConfig(**COHORT)),
    )


def _heldout(cohort):
    return [r for r in cohort.recordings if r.session.role == "heldout"]


def _stack(rec, source):
    return np.stack([rec.load(source, cam).keypoints for cam in rec.session.cameras])


def _git_archive_ok(commit: str) -> bool:
    try:
        return (
            subprocess.run(
                ["git", "-C", str(REPO), "cat-file", "-e", f"{commit}^{{commit}}"], capture_output=True
            ).returncode
            == 0
        )
    except OSError:
        return False


def test_caregiver_off_is_the_cohort_of_the_code_before_it(tmp_path):
    if not _git_archive_ok(BEFORE_CAREGIVER):
        pytest.skip("the repository's history (the commit before the caregiver) is not available")
    old = tmp_path / "old_src"
    old.mkdir()
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", BEFORE_CAREGIVER, "mvbench"], capture_output=True, check=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
    cfg = dict(subjects=1, train_subjects=1, recordings_per_session=2, frames=24, cameras=3, seed=4)
    script = (
        "import sys; from mvbench.synth import SynthConfig, write_cohort; import mvbench; "
        f"assert mvbench.__file__.startswith({str(old)!r}); "
        f"[write_cohort(sys.argv[1] + '/' + f, SynthConfig(**{cfg!r}, keypoint_form=f))"
        " for f in ('packed', 'plain')]"
    )
    env = dict(os.environ, PYTHONPATH=str(old))
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "old")], check=True, env=env, cwd=tmp_path)
    for form in ("packed", "plain"):
        write_cohort(tmp_path / "new" / form, SynthConfig(**cfg, keypoint_form=form, caregiver=0.0))
    assert hashes(tmp_path / "new") == hashes(tmp_path / "old") and len(hashes(tmp_path / "old")) > 30


def test_only_the_caregivers_recordings_change(tmp_path, pair):
    _, without = pair
    half = write_cohort(tmp_path / "half", SynthConfig(**COHORT, caregiver=0.5))
    chosen = caregiver_recordings(SynthConfig(**COHORT, caregiver=0.5))
    assert 0 < len(chosen) < 4 and all(r.startswith("infant") for r in chosen)
    assert load_toml(half.path / "cohort.toml")["caregiver"] == chosen
    assert "caregiver" not in load_toml(without.path / "cohort.toml")["config"]
    for rec in half.recordings:
        a, b = hashes(rec.path), hashes(without.path / rec.id)
        assert (a == b) == (rec.id not in chosen)
    assert caregiver_recordings(SynthConfig(**COHORT, caregiver=1.0)) == [r.id for r in _heldout(without)]


def test_sources_hold_both_people_and_the_identities_match_the_slots(pair):
    cohort, _ = pair
    assert validate_cohort(cohort) == []
    for rec in _heldout(cohort):
        gt = load_ground_truth(rec.ground_truth_path)
        rig = read_rig(rec.session.path / "calibration_true.toml")
        truth = {0: rig.project(gt["keypoints_3d"]), 1: rig.project(gt["caregiver_keypoints_3d"])}
        for source, K in (("sapiens", 308), ("sam3d-sim", 70)):
            ident = gt[f"identity_{source}"]
            C, T = len(rec.session.cameras), FRAMES
            assert ident.dtype == np.int8 and ident.shape == (C, T, 2)
            kp = _stack(rec, source)
            assert kp.shape == (C, T, 2, K, 3)
            assert np.isnan(kp[ident < 0][..., :2]).all() and np.all(kp[ident < 0][..., 2] == 0)
            assert np.array_equal(ident.max(-1) >= 0, np.ones((C, T), bool))  # someone in every frame
            for who in (0, 1):
                c, t, s = np.nonzero(ident == who)
                k = kp[c, t, s]  # [N, K, 3]
                own, other = truth[who][c, t, :K], truth[1 - who][c, t, :K]
                ok = k[..., 2] > 0.3
                e_own = np.where(ok, np.linalg.norm(k[..., :2] - own, axis=-1), np.nan)
                e_other = np.where(ok, np.linalg.norm(k[..., :2] - other, axis=-1), np.nan)
                slot_own, slot_other = np.nanmedian(e_own, axis=1), np.nanmedian(e_other, axis=1)
                assert np.all(slot_own < slot_other)  # every slot's label is right
                # within the noise: 2 px (5 px occluded) for the teacher; the model's own bias ~10 px
                assert np.nanmedian(e_own) < (5.0 if source == "sapiens" else 20.0)
                assert np.nanmedian(e_other) > 100.0
            # the slot order varies: the infant is in the first slot of some frames, the second of others
            both = (ident >= 0).all(-1)
            share = np.mean(ident[both][:, 0] == 0)
            assert 0.3 < share < 0.7


def test_caregiver_in_view_is_where_its_slot_is_and_changes_in_some_cameras(pair):
    cohort, _ = pair
    for rec in _heldout(cohort):
        gt = load_ground_truth(rec.ground_truth_path)
        in_view = gt["caregiver_in_view"]
        for source in ("sapiens", "sam3d-sim"):
            assert np.array_equal((gt[f"identity_{source}"] == 1).any(-1), in_view)
        always, changes = in_view.all(1), (np.diff(in_view.astype(np.int8), axis=1) != 0).any(1)
        # it enters or leaves some cameras' views while others see it throughout
        assert always.any() and changes.any(), (rec.id, in_view.mean(1))
        # in view: at least 6 of its main keypoints in the image (recounted here; a point far off-axis
        # that the lens polynomial folds back into the image is told by its pixel not undistorting
        # to its own direction)
        rig = read_rig(rec.session.path / "calibration_true.toml")
        main_kp = gt["caregiver_keypoints_3d"][:, MAIN_KEYPOINTS]
        px, cam = rig.project(main_kp), rig.world_to_camera(main_kp)
        w, h = rig.cameras[0].size
        with np.errstate(all="ignore"):
            back = rig.undistort(px)
            own = np.linalg.norm(back - cam[..., :2] / cam[..., 2:], axis=-1) < 1e-4
        inside = (
            (cam[..., 2] > 1)
            & own
            & (px[..., 0] >= 0)
            & (px[..., 0] <= w - 1)
            & (px[..., 1] >= 0)
            & (px[..., 1] <= h - 1)
        )
        assert np.mean((inside.sum(-1) >= 6) == in_view) > 0.995


def test_the_caregiver_is_detected_more_confidently_than_the_infant(pair):
    cohort, _ = pair
    for source in ("sapiens", "sam3d-sim"):
        conf = {0: [], 1: []}
        best_is_caregiver = []
        for rec in _heldout(cohort):
            ident = load_ground_truth(rec.ground_truth_path)[f"identity_{source}"]
            kp = _stack(rec, source)
            for who in (0, 1):
                c = kp[ident == who][..., 2]
                conf[who].append(c[c > 0])
            both = (ident >= 0).all(-1)
            score = np.nan_to_num(kp[..., 2]).mean(-1)  # [C, T, P] mean keypoint confidence
            best = np.take_along_axis(ident, score.argmax(-1)[..., None], -1)[..., 0]
            best_is_caregiver.append(best[both] == 1)
        infant, caregiver = (np.median(np.concatenate(conf[w])) for w in (0, 1))
        assert caregiver > infant + 0.04, (source, infant, caregiver)
        # a choice by confidence picks the caregiver in a good share of the frames where both are seen
        assert np.concatenate(best_is_caregiver).mean() > 0.25, source


def test_the_infant_is_missed_as_a_whole_in_about_6_percent_of_camera_frames_with_the_caregiver(pair):
    cohort, _ = pair
    missed, elsewhere = [], []
    for rec in _heldout(cohort):
        gt = load_ground_truth(rec.ground_truth_path)
        for source in ("sapiens", "sam3d-sim"):
            infant = (gt[f"identity_{source}"] == 0).any(-1)
            missed.append(~infant[gt["caregiver_in_view"]])
            elsewhere.append(~infant[~gt["caregiver_in_view"]])
    rate = np.concatenate(missed).mean()
    assert np.concatenate(missed).size > 3000
    assert abs(rate - INFANT_MISS_RATE) < 0.02, rate
    assert not np.concatenate(elsewhere).any()  # only while the caregiver is there


def test_the_infants_draws_are_those_of_the_caregiver_free_cohort(pair):
    cohort, without = pair
    for rec, free in zip(_heldout(cohort), _heldout(without)):
        gt, gt_free = load_ground_truth(rec.ground_truth_path), load_ground_truth(free.ground_truth_path)
        assert np.array_equal(gt["sapiens_outlier"], gt_free["sapiens_outlier"])  # the same outliers
        assert all(np.array_equal(gt[k], gt_free[k]) for k in POSE_KEYS)
        # visibility: the infant's own, less what the caregiver hides
        assert np.array_equal(gt["visibility"], gt_free["visibility"] & ~gt["occluded_by_caregiver"])
        assert gt["occluded_by_caregiver"].any()
        rig = read_rig(rec.session.path / "calibration_true.toml")
        clean = rig.project(gt["keypoints_3d"])
        for source in ("sapiens", "sam3d-sim"):
            ident = gt[f"identity_{source}"]
            c, t, s = np.nonzero(ident == 0)
            mine = _stack(rec, source)[c, t, s]  # [N, K, 3] the infant where it is detected
            theirs = _stack(free, source)[c, t]
            if source == "sam3d-sim":  # the same 2D and 3D, other confidences (person scores)
                np.testing.assert_array_equal(mine[..., :2], theirs[..., :2])
                m3, f3 = (
                    np.stack([r.load(source, cam).people_3d() for cam in r.session.cameras])
                    for r in (rec, free)
                )
                np.testing.assert_array_equal(m3[c, t, s], f3[c, t, 0])
                continue
            same = (gt["visibility"] == gt_free["visibility"])[c, t]
            np.testing.assert_array_equal(mine[same], theirs[same])  # bit for bit where it is not hidden
            # hidden by the caregiver: the same normal draws at 2.5× the noise, a lower confidence
            hid = ~same & ~gt["sapiens_outlier"][c, t] & np.isfinite(theirs[..., 0]) & (theirs[..., 2] > 0)
            assert hid.sum() > 50
            k = np.broadcast_to(np.arange(308), hid.shape)[hid]
            ref = clean[c[:, None].repeat(308, 1)[hid], t[:, None].repeat(308, 1)[hid], k]
            np.testing.assert_allclose(mine[hid][:, :2] - ref, 2.5 * (theirs[hid][:, :2] - ref), atol=2e-3)
            assert np.all(mine[hid][:, 2] <= 0.5) and np.all(theirs[hid][:, 2] >= 0.7)


def test_the_caregiver_reaches_over_and_touches_the_infant(pair):
    cohort, _ = pair
    for rec in _heldout(cohort):
        gt = load_ground_truth(rec.ground_truth_path)
        infant, adult = gt["keypoints_3d"], gt["caregiver_keypoints_3d"]
        assert adult.shape == infant.shape == (FRAMES, 308, 3)
        hand = np.linalg.norm(adult[:, HAND, None] - infant[:, None, :70], axis=-1).min(axis=(1, 2))
        assert np.mean(hand < 100.0) > 0.05, rec.id  # a hand at the infant's body in some frames
        assert np.mean(hand > 250.0) > 0.2  # and away from it in others
        # adult limbs (~3.9× the infant template's); kneeling: its head 0.35-1 m above the floor
        pairs = [
            ("left_shoulder", "left_elbow"),
            ("left_elbow", "left_wrist"),
            ("left_hip", "left_knee"),
            ("left_knee", "left_ankle"),
        ]

        def limbs(k):
            return sum(np.linalg.norm(k[:, G[a]] - k[:, G[b]], axis=-1).mean() for a, b in pairs)

        assert 3.0 < limbs(adult) / limbs(infant) < 5.0
        assert np.all((adult[:, G["nose"], 2] > 350) & (adult[:, G["nose"], 2] < 1000))
        assert np.percentile(adult[:, :70, 2], 0.5) > -20  # on the floor, not through it
        step = np.linalg.norm(np.diff(adult[:, :70], axis=0), axis=-1)  # mm per frame at 30 fps
        body = [G[n] for n in ("neck", "nose", "left_shoulder", "right_shoulder", "left_hip", "right_hip")]
        assert step[:, body].max() < 60.0 and step.max() < 120.0, (step[:, body].max(), step.max())  # smooth


def test_ground_truth_keys(pair):
    cohort, without = pair
    rec = _heldout(cohort)[0]
    with np.load(rec.ground_truth_path) as z:
        stored = set(z.files)
    assert {
        "caregiver_root_R",
        "caregiver_root_t",
        "caregiver_joint_rotvec",
        "caregiver_log_scale",
        "caregiver_expression",
        "caregiver_in_view",
        "occluded_by_caregiver",
        "identity_sapiens",
        "identity_sam3d-sim",
    } <= stored
    assert "caregiver_keypoints_3d" not in stored
    gt = load_ground_truth(rec.ground_truth_path)
    pose = BodyPose(**{k: gt[f"caregiver_{k}"] for k in POSE_KEYS})
    assert np.array_equal(gt["caregiver_keypoints_3d"], pose.keypoints())
    only = load_ground_truth(rec.ground_truth_path, keys=("caregiver_keypoints_3d",))
    assert list(only) == ["caregiver_keypoints_3d"]
    C = len(rec.session.cameras)
    assert gt["caregiver_in_view"].shape == (C, FRAMES)
    assert gt["occluded_by_caregiver"].shape == (C, FRAMES, 308)
    for free in without.recordings + [r for r in cohort.recordings if r.session.role == "train"]:
        with np.load(free.ground_truth_path) as z:
            assert not any(k.startswith(("caregiver", "identity", "occluded")) for k in z.files)
        assert "caregiver_keypoints_3d" not in load_ground_truth(free.ground_truth_path)
        with pytest.raises(InputError, match="no caregiver"):
            load_ground_truth(free.ground_truth_path, keys=("caregiver_keypoints_3d",))
    train = [r for r in cohort.recordings if r.session.role == "train"]
    assert train and all(not rec.load("sapiens", "cam01").multi for rec in train)


def test_occlusion_by_capsules_against_sampled_sight_lines():
    """A capsule hides exactly the points whose sight line passes within its radius (checked
    against points sampled every ~2 mm along each sight line), the culling included."""
    rng = np.random.default_rng(3)
    centers = np.array([[0.0, -1500.0, 900.0], [1400.0, 300.0, 1100.0], [-900.0, 900.0, 600.0]])
    T = 3
    points = rng.normal(0, 120, (T, 308, 3)) + np.array([0, 0, 100.0])
    points[:, 70:] = points[:, :1] + rng.normal(0, 40, (T, 238, 3))  # a face: a tight group
    a = rng.normal(0, 250, (T, 4, 3)) + np.array([0, 0, 350.0])
    b = a + rng.normal(0, 200, (T, 4, 3))
    radius = np.array([130.0, 60.0, 40.0, 85.0])
    hidden = occluded_by_capsules(centers, points, a, b, radius)
    s = np.linspace(0, 1, 1001)[:, None, None, None]
    for c, cam in enumerate(centers):
        line = cam + s * (points - cam)  # [S, T, K, 3] samples along the sight lines
        d = np.full((T, 308, len(radius)), np.inf)
        for k in range(len(radius)):
            ab = b[:, k] - a[:, k]  # [T, 3]
            along = np.einsum("stkd,td->stk", line - a[None, :, None, k], ab) / np.sum(ab * ab, -1)[:, None]
            u = np.clip(along, 0, 1)
            closest = a[None, :, None, k] + u[..., None] * ab[None, :, None]
            d[..., k] = np.linalg.norm(line - closest, axis=-1).min(0)
        brute = (d < radius - 2.0).any(-1)
        clear = (d > radius + 2.0).all(-1)
        assert np.all(hidden[c][brute]) and not np.any(hidden[c][clear])
        assert brute.sum() > 20 and clear.sum() > 20


def test_visibility_with_head_normals_only_keeps_the_body_and_frees_the_head():
    from mvbench.synth.motion import sample_motion

    pose = sample_motion(np.random.default_rng(0), 20, 30.0)
    pos, rot = pose.joints()
    kp = pose.keypoints()
    K = np.array([[1200.0, 0, 960], [0, 1200, 540], [0, 0, 1]])
    cams = []
    for i, center in enumerate([(0, -1500, 800.0), (0, 0, -1500.0), (1500, 200, 300.0)]):
        R, t = look_at(np.array(center), (0, 0, 0))
        cams.append(Camera(f"c{i}", (1920, 1080), K, np.zeros(5), R, t))
    rig = Rig(cams)
    full = visibility(rig, pos, rot, kp, pose.log_scale)
    fast = visibility(rig, pos, rot, kp, pose.log_scale, head_by_normals_only=True)
    head = np.r_[0:5, 70:308]
    body = np.setdiff1d(np.arange(308), head)
    assert np.array_equal(full[:, :, body], fast[:, :, body])
    assert np.all(fast[:, :, head] >= full[:, :, head])  # the torso test only ever hides more


def test_video_draws_the_caregiver_over_what_it_hides(pair):
    from mvbench.synth.video import render_camera

    rec = _heldout(pair[0])[0]
    gt = load_ground_truth(rec.ground_truth_path)
    rig = read_rig(rec.session.path / "calibration_true.toml")
    hidden = gt["occluded_by_caregiver"][:, :, :70].sum(-1)  # [C, T]
    c, t = np.unravel_index(np.argmax(hidden), hidden.shape)
    assert hidden[c, t] >= 5
    cam = rig.cameras[c]
    frames = [
        render_camera(cam, gt["keypoints_3d"][t : t + 1], cam.size, cg)[0]
        for cg in (None, gt["caregiver_keypoints_3d"][t : t + 1])
    ]
    px = np.rint(cam.project(gt["keypoints_3d"][t, :70])).astype(int)
    w, h = cam.size
    k = np.nonzero(
        gt["occluded_by_caregiver"][c, t, :70]
        & (px[:, 0] >= 0)
        & (px[:, 0] < w)
        & (px[:, 1] >= 0)
        & (px[:, 1] < h)
    )[0]
    changed = np.any(frames[0][px[k, 1], px[k, 0]] != frames[1][px[k, 1], px[k, 0]], axis=-1)
    assert changed.mean() > 0.8  # the caregiver is painted over the infant's hidden keypoints
    assert len(CAPSULES) == 12


def test_cli_synth_caregiver(tmp_path, capsys):
    out = tmp_path / "cli"
    args = [
        "synth",
        str(out),
        "--subjects",
        "1",
        "--train-subjects",
        "1",
        "--recordings",
        "2",
        "--frames",
        "12",
        "--cameras",
        "3",
        "--seed",
        "4",
        "--no-board-videos",
        "--caregiver",
        "1",
    ]
    assert main(args) == 0
    assert "2 with a caregiver" in capsys.readouterr().out
    c = load_cohort(out)
    assert validate_cohort(c) == [] and load_toml(out / "cohort.toml")["config"]["caregiver"] == 1.0
    kp = c.recordings[0].load("sapiens", "cam01")
    assert kp.multi and kp.keypoints.shape == (12, 2, 308, 3) and kp.bbox.shape == (12, 2, 4)
    assert main(["synth", str(tmp_path / "bad"), "--caregiver", "1.5", "--no-board-videos"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "caregiver" in err[0]
    with pytest.raises(InputError, match="caregiver"):
        SynthConfig(caregiver=-0.1)


def test_the_caregiver_is_array_work(tmp_path):
    """The Python calls a caregiver cohort makes do not grow with its frames: everything per frame,
    keypoint and camera is vectorised."""
    import cProfile
    import pstats

    def calls(frames):
        prof = cProfile.Profile()
        prof.enable()
        write_cohort(
            tmp_path / f"f{frames}",
            SynthConfig(subjects=1, train_subjects=0, frames=frames, cameras=4, caregiver=1.0),
        )
        prof.disable()
        return pstats.Stats(prof).total_calls

    write_cohort(
        tmp_path / "warm", SynthConfig(subjects=1, train_subjects=0, frames=8, cameras=4, caregiver=1.0)
    )
    small, large = calls(16), calls(64)
    assert large <= small * 1.01 + 50, (small, large)
