"""Several people per camera: association across cameras, tracks, the subject rule, the matching of
a model's people to the subject (mvbench.people), on synthetic scenes with known identities."""

import re

import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.people import (
    AssociationParams,
    MatchCounts,
    SubjectRule,
    best_scoring,
    identify,
    match_subject,
    parse_subject,
)
from mvbench.skeleton import ADULT_LOG_SCALE, keypoints_world
from mvbench.synth import nominal_rig, sample_motion
from mvbench.synth.detections import project_rig

T = 120
FPS = 30.0


def _body(seed: int, frames: int, adult: bool, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    pose = sample_motion(
        np.random.default_rng(seed), frames, FPS, log_scale=ADULT_LOG_SCALE if adult else None
    )
    pos, rot = pose.joints()
    return keypoints_world(pos, rot, pose.log_scale, pose.expression) + np.asarray(offset)


@pytest.fixture(scope="module")
def scene():
    """An 8-camera rig, an infant on the mat and an adult beside it (world mm, [T, 308, 3])."""
    rig = nominal_rig(np.random.default_rng(3), 8)
    return rig, _body(1, T, adult=False), _body(2, T, adult=True, offset=(850.0, 0.0, 0.0))


def detect(rig, bodies, seed=0, noise_px=2.0, conf=(0.8, 0.95), shuffle=True):
    """Detections of ``bodies`` in every camera, slots in random order per camera and frame.

    Returns ``(people [C, T, P, 308, 3], slot_of [C, T, B])``: the slot holding each body."""
    rng = np.random.default_rng(seed)
    C, B = len(rig), len(bodies)
    frames = bodies[0].shape[0]
    kp = np.full((C, frames, B, 308, 3), np.nan)
    kp[..., 2] = 0.0
    order = np.stack([rng.permutation(B) if shuffle else np.arange(B) for _ in range(C * frames)]).reshape(
        C, frames, B
    )
    for b, body in enumerate(bodies):
        px, front = project_rig(rig, body)
        xy = px + noise_px * rng.standard_normal(px.shape)
        c_idx, t_idx = np.meshgrid(np.arange(C), np.arange(frames), indexing="ij")
        slot = order[..., b]
        kp[c_idx, t_idx, slot, :, :2] = np.where(front[..., None], xy, np.nan)
        kp[c_idx, t_idx, slot, :, 2] = np.where(front, conf[b], 0.0)
    return kp, order


def remove(kp, slot_of, body, cams=slice(None), frames=slice(None)):
    """Blank one body's detections in some cameras / frames (its slot becomes empty)."""
    C, Tn = kp.shape[:2]
    c_idx, t_idx = np.meshgrid(np.arange(C), np.arange(Tn), indexing="ij")
    mask = np.zeros((C, Tn), bool)
    mask[cams, frames] = True
    s = slot_of[..., body]
    kp[c_idx[mask], t_idx[mask], s[mask]] = np.nan
    kp[c_idx[mask], t_idx[mask], s[mask], :, 2] = 0.0


def run(rig, kp, rule=SubjectRule(), **kw):
    return identify(
        rig, kp, "goliath308", np.arange(kp.shape[1]), FPS, rule, AssociationParams(**kw), where="rec01"
    )


def test_subject_is_the_infant_through_slot_order_changes(scene):
    rig, infant, adult = scene
    kp, slot_of = detect(rig, [infant, adult])
    ident = run(rig, kp)
    assert np.array_equal(ident.subject_slot, slot_of[..., 0])
    sizes = sorted(t.size_mm for t in ident.tracks)
    assert len(ident.tracks) == 2 and 350 < sizes[0] < 750 and 1400 < sizes[1] < 2100
    # every detection carries its body's track
    adult_track = next(t.id for t in ident.tracks if t.id != ident.subject)
    c, t = np.meshgrid(np.arange(len(rig)), np.arange(T), indexing="ij")
    assert np.all(ident.person_track[c, t, slot_of[..., 1]] == adult_track)
    assert "track 1" in ident.describe() or "track 2" in ident.describe()


def test_largest_rule_and_a_person_seen_by_two_cameras(scene):
    rig, infant, adult = scene
    kp, slot_of = detect(rig, [infant, adult], seed=1)
    remove(kp, slot_of, 1, cams=slice(2, None))  # the adult only in cam01, cam02
    ident = run(rig, kp, parse_subject("largest"))
    assert np.array_equal(ident.subject_slot[:2], slot_of[:2, :, 1])
    assert np.all(ident.subject_slot[2:] == -1)
    tr = next(t for t in ident.tracks if t.id == ident.subject)
    assert tr.cameras == pytest.approx(2.0) and tr.frames == T
    assert np.array_equal(run(rig, kp).subject_slot, slot_of[..., 0])  # and the infant by default


def test_a_camera_that_sees_only_the_caregiver(scene):
    rig, infant, adult = scene
    kp, slot_of = detect(rig, [infant, adult], seed=2)
    remove(kp, slot_of, 0, cams=slice(3, 4))  # cam04: the caregiver only
    ident = run(rig, kp)
    want = slot_of[..., 0].copy()
    want[3] = -1
    assert np.array_equal(ident.subject_slot, want)
    adult_track = next(t.id for t in ident.tracks if t.id != ident.subject)
    assert np.all(ident.person_track[3, np.arange(T), slot_of[3, :, 1]] == adult_track)


def test_people_in_contact(scene):
    """The adult's right hand on the infant's chest in every frame: its wrist and fingers are
    within a few cm of the infant's torso in every image."""
    rig, infant, adult = scene
    hand = adult[:, 41]  # right wrist
    chest = 0.5 * (infant[:, 5] + infant[:, 6])
    touching = adult + (chest - hand)[:, None] + np.array([0.0, 0.0, 40.0])
    kp, slot_of = detect(rig, [infant, touching], seed=3)
    assert np.median(np.linalg.norm(touching[:, 41] - chest, axis=-1)) < 50
    ident = run(rig, kp)
    assert np.mean(ident.subject_slot == slot_of[..., 0]) == 1.0


def test_missing_joints_and_whole_person_misses(scene):
    rng = np.random.default_rng(4)
    rig, infant, adult = scene
    kp, slot_of = detect(rig, [infant, adult], seed=4)
    drop = rng.random(kp.shape[:4]) < 0.2
    kp[drop] = np.nan
    kp[..., 2][drop] = 0.0
    missed = rng.random((len(rig), T)) < 0.06
    c, t = np.nonzero(missed)
    kp[c, t, slot_of[c, t, 0]] = np.nan
    kp[c, t, slot_of[c, t, 0], :, 2] = 0.0
    ident = run(rig, kp)
    want = np.where(missed, -1, slot_of[..., 0])
    assert np.mean(ident.subject_slot == want) >= 0.995
    assert np.all(ident.subject_slot[missed] == -1)


def test_caregiver_who_leaves_and_comes_back_keeps_its_track(scene):
    rig, infant, adult = scene
    kp, slot_of = detect(rig, [infant, adult], seed=5)
    remove(kp, slot_of, 1, frames=slice(30, 100))  # gone for 70 frames (2.3 s > max_gap_s)
    ident = run(rig, kp)
    assert len(ident.tracks) == 2
    adult_track = next(t.id for t in ident.tracks if t.id != ident.subject)
    keep = np.r_[0:30, 100:T]
    c = np.arange(len(rig))[:, None]
    assert np.all(ident.person_track[c, keep[None], slot_of[:, keep, 1]] == adult_track)
    tr = next(t for t in ident.tracks if t.id == adult_track)
    assert tr.frames == T - 70 and tr.first_frame == 0 and tr.last_frame == T - 1


def test_track_and_point_rules(scene):
    rig, infant, adult = scene
    kp, slot_of = detect(rig, [infant, adult], seed=6)
    base = run(rig, kp)
    adult_track = next(t.id for t in base.tracks if t.id != base.subject)
    assert np.array_equal(run(rig, kp, SubjectRule("track", track=adult_track)).subject_slot, slot_of[..., 1])
    near_adult = parse_subject("point:850,0,100")
    assert near_adult.point == (850.0, 0.0, 100.0)
    assert np.array_equal(run(rig, kp, near_adult).subject_slot, slot_of[..., 1])
    with pytest.raises(InputError, match="track:9 does not exist"):
        run(rig, kp, SubjectRule("track", track=9))


@pytest.mark.parametrize("text", ["biggest", "track:x", "point:1,2", ""])
def test_subject_rule_typos(text):
    with pytest.raises(InputError, match="not one of"):
        parse_subject(text, "--subject")


def test_two_people_of_similar_size_warn(scene):
    rig, infant, _ = scene
    twin = _body(7, T, adult=False, offset=(0.0, 700.0, 0.0))
    kp, slot_of = detect(rig, [infant, twin], seed=7)
    ident = run(rig, kp)
    assert len(ident.warnings) == 1
    assert "rec01" in ident.warnings[0] and "--subject track:N" in ident.warnings[0]


def test_no_person_in_two_cameras(scene):
    rig, infant, _ = scene
    kp, slot_of = detect(rig, [infant], seed=8)
    remove(kp, slot_of, 0, cams=slice(1, None))  # only cam01 sees anyone
    ident = run(rig, kp)
    assert ident.subject == -1 and np.all(ident.subject_slot == -1)
    assert "nobody was associated" in ident.warnings[0]


# ---- a model's people matched to the subject ------------------------------------------------


def _two(frames=6, gap=400.0):
    """A subject at a known place and a second person ``gap`` px to its right, in every frame."""
    rng = np.random.default_rng(0)
    subject = rng.uniform(500, 700, (frames, 17, 2))
    people = np.full((frames, 2, 17, 3), np.nan)
    people[:, 0, :, :2] = subject + rng.normal(0, 3, subject.shape)
    people[:, 1, :, :2] = subject + [gap, 0]
    people[:, 0, :, 2], people[:, 1, :, 2] = 0.7, 0.9  # the other person scores higher
    return people, subject


def test_identity_errors_counted_exactly():
    people, subject = _two()
    # frame 1: the two slots swapped (still an identity error: the other person scores higher)
    people[1] = people[1, ::-1]
    # frame 2: only the other person detected
    people[2, 0] = np.nan
    people[2, 0, :, 2] = 0.0
    # frame 3: the subject scores higher
    people[3, 0, :, 2] = 0.95
    # frame 4: nobody
    people[4] = np.nan
    people[4, ..., 2] = 0.0
    slot, in_view = match_subject(people, subject, (1920, 1080))
    assert slot.tolist() == [0, 1, -1, 0, -1, 0]
    assert best_scoring(people).tolist() == [1, 0, 1, 0, -1, 1]
    counts = MatchCounts.of(slot, best_scoring(people), in_view)
    assert counts == MatchCounts(in_view=6, detected=5, missed=2, identity_errors=4)


def test_people_in_contact_are_told_apart_in_2d():
    """The other person's hand on the subject (a few joints on top of it): the median decides."""
    people, subject = _two(gap=300.0)
    people[:, 1, :4, :2] = subject[:, :4] + 2.0  # four of 17 joints touching
    slot, _ = match_subject(people, subject, (1920, 1080))
    assert slot.tolist() == [0] * 6


def test_subject_outside_the_image_is_not_missed():
    people, subject = _two()
    slot, in_view = match_subject(people, subject + 5000.0, (1920, 1080))
    assert not in_view.any() and np.all(slot == -1)
    assert MatchCounts.of(slot, best_scoring(people), in_view) == MatchCounts()


# ---- the several-people keypoint form: files and bad input ---------------------------------


def _multi(T_=4, P=3, J=17, seed=0):
    from mvbench.keypoints import KeypointSet

    rng = np.random.default_rng(seed)
    k = rng.uniform(0, 500, (T_, P, J, 3)).astype(np.float32)
    k[..., 2] = rng.uniform(0.1, 1, (T_, P, J))
    k[1, 2] = np.nan
    k[1, 2, :, 2] = 0.0
    return KeypointSet(
        k,
        np.arange(T_) * 10,
        "coco17",
        bbox=rng.uniform(0, 9, (T_, P, 4)).astype(np.float32),
        person_id=np.tile(np.arange(P), (T_, 1)),
    )


@pytest.mark.parametrize("packed", [False, True])
def test_several_people_round_trip(tmp_path, packed):
    from mvbench.keypoints import read_keypoints, write_keypoints

    kp = _multi()
    write_keypoints(tmp_path / "a.npz", kp, packed=packed)
    back = read_keypoints(tmp_path / "a.npz")
    assert back.multi and back.n_people == 3 and back.keypoints.shape == (4, 3, 17, 3)
    np.testing.assert_allclose(back.keypoints, kp.keypoints, atol=0.008 if packed else 0, equal_nan=True)
    assert np.array_equal(back.person_id, kp.person_id) and np.array_equal(back.bbox, kp.bbox)
    sub = read_keypoints(tmp_path / "a.npz", frames=np.array([10, 30]))
    np.testing.assert_allclose(
        sub.keypoints, kp.keypoints[[1, 3]], atol=0.008 if packed else 0, equal_nan=True
    )
    one = kp.select_people(np.array([2, -1, 0, 1]))
    assert one.keypoints.shape == (4, 17, 3) and np.isnan(one.keypoints[1, :, :2]).all()
    assert np.all(one.keypoints[1, :, 2] == 0) and np.array_equal(one.keypoints[0], kp.keypoints[0, 2])


def test_several_people_bad_input_exits_2(tmp_path, capsys):
    from mvbench.cli import main
    from mvbench.keypoints import write_keypoints

    kp = _multi()
    crowd = np.full((4, 40, 17, 3), np.nan, np.float32)
    crowd[..., 2] = 0.0
    crowd[2, :, :, :] = 100.0
    crowd[2, :, :, 2] = 0.9
    cases = {
        "crowd": (dict(keypoints=crowd), "frame 20 holds 40 people"),
        "person_id": (dict(person_id=np.zeros((4, 2), np.int64)), "'person_id' must be (4, 3)"),
        "bbox": (dict(bbox=np.zeros((4, 2, 4), np.float32)), "'bbox' must be (4, 3, 4)"),
        "dup_id": (dict(person_id=np.zeros((4, 3), np.int64)), "repeats an id within frame 0"),
    }
    for name, (change, msg) in cases.items():
        arrays = dict(
            keypoints=kp.keypoints,
            frame_index=kp.frame_index,
            layout=np.array("coco17"),
            bbox=kp.bbox,
            person_id=kp.person_id,
        )
        arrays.update(change)
        path = tmp_path / f"{name}.npz"
        np.savez(path, **arrays)
        from mvbench.keypoints import read_keypoints

        with pytest.raises(InputError, match=re.escape(msg)) as err:
            read_keypoints(path)
        assert str(path) in str(err.value)
    # and validate on a cohort says it in one line, exit 2
    from mvbench.camera import Rig
    from mvbench import write_rig
    from mvbench.synth.rig import ring_rig

    sess = tmp_path / "cohort" / "infant01" / "s1"
    (sess / "rec01" / "keypoints" / "m").mkdir(parents=True)
    rig: Rig = ring_rig(2)
    write_rig(rig, sess / "calibration.toml")
    (sess / "session.toml").write_text('cameras = ["cam01", "cam02"]\n')
    write_keypoints(sess / "rec01" / "keypoints" / "m" / "cam01.npz", kp)
    np.savez(
        sess / "rec01" / "keypoints" / "m" / "cam02.npz",
        keypoints=crowd,
        frame_index=kp.frame_index,
        layout=np.array("coco17"),
    )
    assert main(["validate", str(tmp_path / "cohort")]) == 2
    err = capsys.readouterr()
    assert "cam02.npz" in err.out + err.err and "frame 20 holds 40 people" in err.out + err.err
    assert "cam01.npz" not in err.out + err.err


def test_session_subject_setting(tmp_path):
    from mvbench.cohort import read_session

    sess = tmp_path / "s1"
    sess.mkdir()
    (sess / "session.toml").write_text('cameras = ["cam01"]\n[people]\nsubject = "Track:3"\n')
    assert read_session(sess).subject_rule == "track:3"
    (sess / "session.toml").write_text('cameras = ["cam01"]\n[people]\nsubject = "tallest"\n')
    with pytest.raises(InputError, match=r"session.toml \[people\] subject.*'tallest' is not one of"):
        read_session(sess)
    (sess / "session.toml").write_text('cameras = ["cam01"]\n[people]\nsubjet = "largest"\n')
    with pytest.raises(InputError, match="unknown key"):
        read_session(sess)
