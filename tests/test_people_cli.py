"""A caregiver in view, through the CLI alone: multi-person OpenPose JSON → ``import openpose`` →
``triangulate`` → ``evaluate`` → ``overlay``, against the same recording without the caregiver."""

import json

import numpy as np
import pandas as pd
import pytest

from mvbench import write_rig
from mvbench.cli import main
from mvbench.layouts import convert, get_layout
from mvbench.skeleton import ADULT_LOG_SCALE, keypoints_world
from mvbench.synth import nominal_rig, sample_motion
from mvbench.synth.detections import in_image, project_rig

T, C, FPS = 60, 6, 30.0


def _body(seed, adult, offset):
    pose = sample_motion(np.random.default_rng(seed), T, FPS, log_scale=ADULT_LOG_SCALE if adult else None)
    pos, rot = pose.joints()
    return keypoints_world(pos, rot, pose.log_scale, pose.expression) + np.asarray(offset, float)


def _people(rig, body, rng, noise, conf):
    """``[C, T, 25, 3]`` BODY_25 detections of one body (NaN outside the image)."""
    px, front = project_rig(rig, body)
    xy = px + noise * rng.standard_normal(px.shape)
    ok = front & in_image(xy, (1920, 1080))
    kp = np.concatenate([np.where(ok[..., None], xy, np.nan), np.where(ok, conf, 0.0)[..., None]], -1)
    return convert(kp, "goliath308", "body25")


def _write_json(folder, cams, people_per_frame):
    """OpenPose JSON, one file per camera and frame (``people_per_frame[c][t]``: a list of [25, 3])."""
    for c, cam in enumerate(cams):
        d = folder / f"{cam}_json"
        d.mkdir(parents=True)
        for t in range(T):
            entries = [
                {"person_id": [-1], "pose_keypoints_2d": np.nan_to_num(p).ravel().round(3).tolist()}
                for p in people_per_frame[c][t]
            ]
            (d / f"{cam}_{t:012d}_keypoints.json").write_text(json.dumps({"version": 1.3, "people": entries}))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Two imported cohorts of one recording: with and without a caregiver (the infant's detections
    identical in both), for the reference source and a noisier second model."""
    root = tmp_path_factory.mktemp("caregiver_cli")
    rng = np.random.default_rng(0)
    rig = nominal_rig(np.random.default_rng(11), C)
    calib = root / "calibration.toml"
    write_rig(rig, calib)
    infant = _body(1, False, (0, 0, 0))
    carer = _body(2, True, (850, 0, 0))
    det = {}
    for name, noise in (("ref", 2.0), ("model", 6.0)):
        det[name] = (_people(rig, infant, rng, noise, 0.8), _people(rig, carer, rng, noise, 0.97))
    # the caregiver is in view from the start in cam01–cam03, enters cam04–cam06 at frame 20
    carer_in = np.ones((C, T), bool)
    carer_in[3:, :20] = False
    infant_missed = rng.random((C, T)) < 0.06
    order = rng.random((C, T)) < 0.5
    cohorts = {}
    for with_carer in (True, False):
        jroot = root / ("json_with" if with_carer else "json_without")
        for name, (inf, car) in det.items():
            frames = [[[] for _ in range(T)] for _ in range(C)]
            for c in range(C):
                for t in range(T):
                    people = [] if infant_missed[c, t] else [inf[c, t]]
                    if with_carer and carer_in[c, t]:
                        people = people + [car[c, t]] if order[c, t] else [car[c, t]] + people
                    frames[c][t] = people
            _write_json(jroot / name / "rec01", rig.names, frames)
        out = root / ("with" if with_carer else "without")
        for name, source in (("ref", "openpose"), ("model", "model2")):
            assert (
                main(
                    [
                        "import",
                        "openpose",
                        "--cameras-from",
                        str(jroot / name / "rec01"),
                        "--calibration",
                        str(calib),
                        "--layout",
                        "body25",
                        "--out",
                        str(out),
                        "--subject",
                        "infant01",
                        "--recording",
                        "rec01",
                        "--source",
                        source,
                        "--fps",
                        str(FPS),
                    ]
                )
                == 0
            )
        cohorts[with_carer] = out
    # the model's own first choice (highest mean confidence, missing joints 0) is the caregiver where it
    # is in view and scores higher, or where the infant was missed
    score = lambda kp: np.nan_to_num(kp[..., 2]).mean(-1)  # noqa: E731
    inf_m, car_m = det["model"]
    carer_first = (
        carer_in
        & (infant_missed | (score(car_m) > score(inf_m)))
        & (np.nan_to_num(car_m[..., 2]) > 0).any(-1)
    )
    return dict(
        rig=rig,
        infant=infant,
        carer=carer,
        cohorts=cohorts,
        missed=infant_missed,
        order=order,
        carer_in=carer_in,
        carer_first=carer_first,
    )


def _reference(cohort):
    from mvbench.triangulation import read_triangulation

    sess = cohort / "infant01" / "session"
    assert main(["triangulate", str(sess), "--source", "openpose"]) == 0
    return read_triangulation(sess / "rec01" / "triangulated" / "openpose.npz")


def test_the_reference_follows_the_infant(study, capsys):
    lay = get_layout("body25")
    body = [
        lay.index[n]
        for n in (
            "neck",
            "left_shoulder",
            "right_shoulder",
            "left_elbow",
            "right_elbow",
            "left_wrist",
            "right_wrist",
            "left_hip",
            "right_hip",
            "left_knee",
            "right_knee",
            "left_ankle",
            "right_ankle",
            "nose",
        )
    ]
    truth_inf = convert(study["infant"], "goliath308", "body25")[:, body]
    truth_car = convert(study["carer"], "goliath308", "body25")[:, body]
    (tri, meta), (clean, _) = _reference(study["cohorts"][True]), _reference(study["cohorts"][False])
    printed = capsys.readouterr().out
    assert "several people: subject (smallest)" in printed and "tracks →" in printed
    err = np.linalg.norm(tri.points[:, body] - truth_inf, axis=-1)
    err_clean = np.linalg.norm(clean.points[:, body] - truth_inf, axis=-1)
    nearer_carer = np.linalg.norm(tri.points[:, body] - truth_car, axis=-1) < err
    ok = np.isfinite(err)
    assert np.nanmedian(err) <= 1.10 * np.nanmedian(err_clean)
    assert nearer_carer[ok].mean() <= 0.01
    assert ok.mean() >= 0.99 * np.isfinite(err_clean).mean()
    # the identity decisions: the infant's slot where it was detected, −1 where missed
    slots = meta["subject_slot"]
    want = np.where(
        study["missed"],
        -1,
        np.where(study["order"] & study["carer_in"], 0, np.where(study["carer_in"], 1, 0)),
    )
    assert np.mean(slots == want) >= 0.99
    tracks = pd.read_csv(
        study["cohorts"][True] / "infant01" / "session" / "rec01" / "triangulated" / "openpose.tracks.csv"
    )
    subj = tracks[tracks["subject"] == 1].iloc[0]
    assert 350 < subj["size_mm"] < 750 and tracks["size_mm"].max() > 1400
    assert meta["settings"].endswith("; subject smallest")


def test_the_models_scores_do_not_move(study, tmp_path):
    scores = {}
    for with_carer, cohort in study["cohorts"].items():
        out = tmp_path / f"eval_{with_carer}"
        assert (
            main(
                [
                    "evaluate",
                    str(cohort),
                    "--model",
                    "keypoints:model2",
                    "--reference",
                    "openpose",
                    "--out",
                    str(out),
                    "--no-progress",
                    "--stride",
                    "1",
                ]
            )
            == 0
        )
        r = pd.read_csv(out / "per_recording.csv").set_index(["model", "metric"])["value"]
        scores[with_carer] = r
        ident = pd.read_csv(out / "identity.csv").set_index("model").loc["model2"]
        if with_carer:
            # counted exactly: the infant is in every camera's view in every frame
            assert ident["camera_frames"] == C * T
            assert ident["identity_errors"] == study["carer_first"].sum() > 0
            assert ident["missed"] == study["missed"].sum()
            assert "Identity (several people per camera)" in (out / "summary.md").read_text()
        else:
            assert ident["identity_errors"] == 0
    for metric in ("reproj_px", "gc10", "pck10_body"):
        a, b = scores[True][("model2", metric)], scores[False][("model2", metric)]
        assert a == pytest.approx(b, rel=0.05), metric


def test_overlay_and_bad_subject(study, tmp_path, capsys):
    rec = study["cohorts"][True] / "infant01" / "session" / "rec01"
    assert main(["overlay", str(rec), "--source", "openpose", "--frames", "30", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "infant01_session_rec01_frame30.png").stat().st_size > 1000
    sess = study["cohorts"][True] / "infant01" / "session"
    assert main(["triangulate", str(sess), "--source", "openpose", "--subject", "track:99", "--force"]) == 2
    assert "track:99 does not exist" in capsys.readouterr().err
    assert main(["triangulate", str(sess), "--source", "openpose", "--subject", "tallest"]) == 2
