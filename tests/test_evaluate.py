"""The evaluation harness on a synthetic cohort with ground truth (metric definitions: docs/metrics.md).

The cohort has noise-free Sapiens detections, so the triangulated reference equals the truth and
every metric has a value known in advance: a model whose 3D is the truth under a similarity
transform has PA-MPJPE ≈ 0; exactly-``d`` mm per-joint noise gives PA-MPJPE just under ``d``; a
2D offset of 3 px gives PCK@2 = 0 and PCK@5 = 1; the reference against itself has PCK = 1.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mvbench import KeypointSet, read_keypoints, write_keypoints
from mvbench.rotations import rotvec_to_matrix
from mvbench.cohort import load_cohort
from mvbench.errors import InputError
from mvbench.evaluate import METRICS, EvalOptions, run_evaluation
from mvbench.layouts import convert, joint_set
from mvbench.synth import load_ground_truth

HERE = Path(__file__).resolve()


# ---- model sources built from the ground truth (used as ``module:<this file>:truth_model``) ----------
class TruthModel:
    """2D = the truth projected (plus ``offset_px``); 3D = the truth in the camera frame, each joint
    moved exactly ``noise_mm`` in a random direction, under the similarity ``scale · R(rotvec) · X +
    shift_mm``."""

    def __init__(self, name, scale, rotvec, shift_mm, noise_mm, offset_px, seed):
        self.name, self.scale, self.noise_mm = name, float(scale), float(noise_mm)
        self.R = rotvec_to_matrix(np.asarray(rotvec, dtype=np.float64))
        self.shift = np.asarray(shift_mm, dtype=np.float64)
        self.offset = np.asarray(offset_px, dtype=np.float64)
        self.seed = seed

    def predict(self, recording, camera, frame_index):
        gt = load_ground_truth(recording.ground_truth_path)
        keep = np.isin(gt["frame_index"], frame_index)
        X, frames = gt["keypoints_3d"][keep][:, :70], gt["frame_index"][keep]
        cam = recording.session.rig()[camera]
        px = cam.project(X) + self.offset
        kp = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
        Xc = cam.world_to_camera(X)
        if self.noise_mm:  # in the truth's units, before the similarity
            rng = np.random.default_rng([self.seed, int(camera[-2:])])
            d = rng.normal(size=Xc.shape)
            Xc = Xc + self.noise_mm * d / np.linalg.norm(d, axis=-1, keepdims=True)
        X3 = self.scale * np.einsum("ij,tkj->tki", self.R, Xc) + self.shift
        return KeypointSet(kp.astype(np.float32), frames, "mhr70", keypoints_3d=X3.astype(np.float32))


class Crashing(TruthModel):
    def predict(self, recording, camera, frame_index):
        if camera == "cam02":
            raise RuntimeError("out of GPU memory")
        return super().predict(recording, camera, frame_index)


class OneCameraOff(TruthModel):
    """The truth, with one camera's 2D shifted (what a badly calibrated camera looks like)."""

    def __init__(self, camera, offset_px):
        super().__init__("offcam", 1.0, (0, 0, 0), (0, 0, 0), 0.0, (0, 0), 0)
        self.camera, self.shift_px = camera, np.asarray(offset_px, np.float32)

    def predict(self, recording, camera, frame_index):
        kp = super().predict(recording, camera, frame_index)
        if camera == self.camera:
            kp.keypoints[..., :2] += self.shift_px
        return kp


def one_camera_off(camera="cam03", offset_px=(12.0, 0.0)):
    return OneCameraOff(camera, offset_px)


def crashing_model():
    return Crashing("crashy", 1.0, (0, 0, 0), (0, 0, 0), 0.0, (0, 0), 0)


def truth_model(
    name="truth",
    scale=1.0,
    rotvec=(0.0, 0.0, 0.0),
    shift_mm=(0.0, 0.0, 0.0),
    noise_mm=0.0,
    offset_px=(0.0, 0.0),
    seed=0,
):
    return TruthModel(name, scale, rotvec, shift_mm, noise_mm, offset_px, seed)


# ---- the cohort --------------------------------------------------------------------------------------
def _derive_source(cohort, name, fn):
    """Write ``keypoints/<name>/`` for every held-out recording from the sapiens files."""
    for rec in cohort.recordings:
        if len(rec.session.cameras) < 2:
            continue
        for cam in rec.session.cameras:
            write_keypoints(rec.keypoint_path(name, cam), fn(rec.load("sapiens", cam)))


def _offset3(kp):
    k = kp.keypoints.copy()
    k[..., 0] += 3.0
    return KeypointSet(k, kp.frame_index, kp.layout)


def _coco(kp):
    return KeypointSet(convert(kp.keypoints, "goliath308", "coco17"), kp.frame_index, "coco17")


@pytest.fixture(scope="module")
def cohort_dir(tmp_path_factory):
    from mvbench.synth import SynthConfig, write_cohort

    root = tmp_path_factory.mktemp("cohort")
    cfg = SynthConfig(
        subjects=2,
        train_subjects=1,
        recordings_per_session=2,
        frames=60,
        cameras=4,
        noise_px=0.0,
        outlier_rate=0.0,
        drop_rate=0.0,
        seed=3,
    )
    cohort = write_cohort(root, cfg, overwrite=True)
    _derive_source(cohort, "offset3", _offset3)
    _derive_source(cohort, "coco", _coco)
    return root


RIGID = f"rigid=module:{HERE}:truth_model:scale=1.37,rotvec=[0.3,-0.2,0.5],shift_mm=[40.0,-25.0,300.0]"
NOISY = f"noisy=module:{HERE}:truth_model:scale=0.8,rotvec=[0.1,0.0,0.2],noise_mm=6.0,seed=1"


@pytest.fixture(scope="module")
def main_run(cohort_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    models = ["keypoints:sapiens", RIGID, NOISY, "keypoints:offset3", "keypoints:coco"]
    ev = run_evaluation(cohort_dir, models, out, progress=False, warn=lambda s: None)
    return ev, out


def _infant(out, model, metric):
    df = pd.read_csv(out / "per_infant.csv")
    return df[(df.model == model) & (df.metric == metric)].sort_values("subject")


# ---- tests -------------------------------------------------------------------------------------------
def test_tables_have_the_contract_columns_and_metric_ids(main_run):
    ev, out = main_run
    per_rec = pd.read_csv(out / "per_recording.csv")
    assert list(per_rec.columns) == [
        "model",
        "subject",
        "session",
        "recording",
        "metric",
        "value",
        "n",
        "reference",
    ]
    assert set(per_rec.reference) == {"robust published (σ 150 mm, gate 0.5, homogeneous DLT)"}
    per_inf = pd.read_csv(out / "per_infant.csv")
    assert list(per_inf.columns) == ["model", "subject", "metric", "value", "n"]
    assert set(per_inf.metric) == set(METRICS)
    assert list(pd.read_csv(out / "summary.csv").columns) == [
        "model",
        "metric",
        "median",
        "niqr",
        "mean",
        "std",
        "n_infants",
    ]
    assert ev.models == ["sapiens", "rigid", "noisy", "offset3", "coco"]
    assert len(per_rec) == 5 * 4 * len(METRICS)  # 5 models × 4 multi-camera recordings
    md = (out / "summary.md").read_text()
    assert "| pa_mpjpe_core11_mm ↓ |" in md and "rigid" in md
    assert "3D reference: robust published (σ 150 mm, gate 0.5, homogeneous DLT)." in md
    problems = pd.read_csv(out / "problems.csv")
    assert problems.subject.tolist() == ["train01"] and "1 camera" in problems.problem[0]


def test_similarity_transformed_truth_scores_zero_pa_mpjpe(main_run):
    _, out = main_run
    for metric in ("pa_mpjpe_core11_mm", "pa_mpjpe_core13_mm", "pa_mpjpe_mhr70_mm"):
        rows = _infant(out, "rigid", metric)
        assert len(rows) == 2 and (rows.n == 2 * 4 * 6).all()  # 2 recordings × 4 cameras × 6 frames
        assert rows.value.max() < 1e-2, metric
    assert _infant(out, "rigid", "reproj_px").value.max() < 1e-3
    assert _infant(out, "rigid", "gc5").value.min() > 0.99


def test_known_per_joint_noise_scores_that_noise(main_run):
    _, out = main_run
    # every joint is exactly 6 mm off; the alignment can only absorb a little of it
    for metric in ("pa_mpjpe_core11_mm", "pa_mpjpe_core13_mm", "pa_mpjpe_mhr70_mm"):
        v = _infant(out, "noisy", metric).value
        assert ((v > 0.8 * 6.0) & (v <= 6.0)).all(), (metric, v.tolist())
    v70 = _infant(out, "noisy", "pa_mpjpe_mhr70_mm").value
    assert (v70 > 0.95 * 6.0).all()  # 70 joints: the 7 similarity dofs absorb almost nothing


def test_pck_of_reference_against_itself_is_one(main_run):
    _, out = main_run
    for metric in ("pck2_body", "pck5_body", "pck10_body", "pck2_face", "pck10_face", "pck10_all"):
        rows = _infant(out, "sapiens", metric)
        assert (rows.value == 1.0).all() and (rows.n > 0).all(), metric
    # only each infant's earliest recording is scored for PCK
    per_rec = pd.read_csv(out / "per_recording.csv")
    pck = per_rec[(per_rec.model == "sapiens") & (per_rec.metric == "pck10_all")]
    assert (pck[pck.recording == "rec02"].n == 0).all() and (pck[pck.recording == "rec01"].n > 0).all()


def test_three_px_offset_gives_pck2_zero_pck5_one(main_run):
    _, out = main_run
    for group in ("body", "face"):
        assert (_infant(out, "offset3", f"pck2_{group}").value == 0.0).all()
        assert (_infant(out, "offset3", f"pck5_{group}").value == 1.0).all()
        assert (_infant(out, "offset3", f"pck10_{group}").value == 1.0).all()


def test_layout_mapping_reports_missing_not_zero(main_run):
    _, out = main_run
    assert (_infant(out, "coco", "pck10_body").value == 1.0).all()  # scored on the 17 joints it has
    body_sapiens = _infant(out, "sapiens", "pck10_body").n.to_numpy()
    assert (_infant(out, "coco", "pck10_body").n.to_numpy() < body_sapiens).all()
    for metric in ("pck10_face", "pa_mpjpe_core11_mm", "pa_mpjpe_mhr70_mm"):
        rows = _infant(out, "coco", metric)
        assert rows.value.isna().all() and (rows.n == 0).all(), metric
    assert (_infant(out, "sapiens", "pa_mpjpe_core11_mm").n == 0).all()  # no 3D output: missing
    summ = pd.read_csv(out / "summary.csv").set_index(["model", "metric"])
    assert summ.loc[("coco", "pck10_face"), "n_infants"] == 0


def test_per_infant_pools_sums_not_means(main_run):
    _, out = main_run
    per_rec = pd.read_csv(out / "per_recording.csv")
    sub = per_rec[
        (per_rec.model == "offset3") & (per_rec.metric == "reproj_px") & (per_rec.subject == "infant01")
    ]
    pooled = (sub.value * sub.n).sum() / sub.n.sum()
    row = _infant(out, "offset3", "reproj_px").iloc[0]
    assert row.value == pytest.approx(pooled, rel=1e-9) and row.n == sub.n.sum()
    summ = pd.read_csv(out / "summary.csv").set_index(["model", "metric"])
    vals = _infant(out, "offset3", "reproj_px").value.to_numpy()
    assert summ.loc[("offset3", "reproj_px"), "mean"] == pytest.approx(vals.mean())
    assert summ.loc[("offset3", "reproj_px"), "std"] == pytest.approx(vals.std(ddof=1))
    q25, q75 = np.percentile(vals, [25, 75])
    assert summ.loc[("offset3", "reproj_px"), "niqr"] == pytest.approx(0.7413 * (q75 - q25))


def test_reference_cached_once_and_reused_by_new_models(cohort_dir, tmp_path):
    out = tmp_path / "out"
    ev = run_evaluation(
        cohort_dir,
        ["keypoints:sapiens", "keypoints:sam3d-sim", "keypoints:offset3"],
        out,
        progress=False,
        warn=lambda s: None,
    )
    assert ev.n_references_built == 4  # once per recording, not once per model
    refs = sorted((out / "cache" / "reference").glob("*.npz"))
    assert [p.name for p in refs] == [f"infant0{i}__s1__rec0{j}.npz" for i in (1, 2) for j in (1, 2)]
    stamps = {p: p.stat().st_mtime_ns for p in refs}
    first = pd.read_csv(out / "per_infant.csv")
    # a new model: reference reused, old results resumed from the result cache
    ev2 = run_evaluation(
        cohort_dir,
        ["keypoints:sapiens", "keypoints:sam3d-sim", "keypoints:coco", "off=keypoints:offset3"],
        out,
        progress=False,
        warn=lambda s: None,
    )
    assert ev2.n_references_built == 0
    assert {p: p.stat().st_mtime_ns for p in refs} == stamps
    assert all(o.results["sam3d-sim"].from_cache and not o.results["coco"].from_cache for o in ev2.outcomes)
    second = pd.read_csv(out / "per_infant.csv")
    ev2b = run_evaluation(
        cohort_dir, ["off=keypoints:offset3", f"{RIGID}"], out, progress=False, warn=lambda s: None
    )
    assert all(o.results["off"].from_cache and not o.results["rigid"].from_cache for o in ev2b.outcomes)
    ev2c = run_evaluation(cohort_dir, [f"{RIGID}"], out, progress=False, warn=lambda s: None)
    assert all(o.results["rigid"].from_cache for o in ev2c.outcomes)  # labelled module sources resume too
    pd.testing.assert_frame_equal(
        first[first.model == "sam3d-sim"].reset_index(drop=True),
        second[second.model == "sam3d-sim"].reset_index(drop=True),
    )
    # an interrupted run: a lost result is recomputed, the rest resumed
    (out / "cache" / "results" / "coco" / "infant02__s1__rec01.json").unlink()
    ev3 = run_evaluation(cohort_dir, ["keypoints:coco"], out, progress=False, warn=lambda s: None)
    fresh = [(o.subject, o.recording) for o in ev3.outcomes if not o.results["coco"].from_cache]
    assert fresh == [("infant02", "rec01")] and ev3.n_references_built == 0
    # a changed input invalidates exactly that recording's reference
    rec = load_cohort(cohort_dir).subject("infant01").recordings[0]
    kp = read_keypoints(rec.keypoint_path("sapiens", "cam01"))
    write_keypoints(rec.keypoint_path("sapiens", "cam01"), kp)
    ev4 = run_evaluation(cohort_dir, ["keypoints:coco"], out, progress=False, warn=lambda s: None)
    assert ev4.n_references_built == 1


def test_refined_reference_is_a_separate_reference(cohort_dir, tmp_path):
    out = tmp_path / "out"
    run_evaluation(cohort_dir, ["keypoints:sam3d-sim"], out, progress=False, warn=lambda s: None)
    ev = run_evaluation(
        cohort_dir,
        ["keypoints:sam3d-sim"],
        out,
        EvalOptions(refine=True),
        progress=False,
        warn=lambda s: None,
    )
    assert ev.n_references_built == 4 and not any(o.results["sam3d-sim"].from_cache for o in ev.outcomes)
    assert "robust + pixel refinement" in (out / "summary.md").read_text()


@pytest.fixture
def broken_cohort(cohort_dir, tmp_path):
    root = tmp_path / "broken"
    shutil.copytree(cohort_dir, root)
    c = load_cohort(root)
    r11, r12 = c.subject("infant01").recordings
    r21, r22 = c.subject("infant02").recordings
    r11.keypoint_path("sam3d-sim", "cam02").write_bytes(b"\x00garbage, not an npz")  # corrupt model file
    r21.keypoint_path("sam3d-sim", "cam03").unlink()  # model misses a camera
    r12.keypoint_path("sapiens", "cam04").unlink()  # reference misses a camera
    for cam in r22.session.cameras:  # a recording without any valid frame
        kp = read_keypoints(r22.keypoint_path("sapiens", cam))
        kp.keypoints[..., 2] = 0.0
        write_keypoints(r22.keypoint_path("sapiens", cam), kp)
    return root


def test_bad_inputs_are_reported_counted_and_the_rest_scored(broken_cohort, tmp_path):
    lines = []
    out = tmp_path / "out"
    models = ["keypoints:sapiens", "keypoints:sam3d-sim", f"module:{HERE}:crashing_model"]
    run_evaluation(broken_cohort, models, out, progress=False, warn=lines.append)
    text = "\n".join(lines)
    assert (
        "model crashy failed on camera cam02 (RuntimeError: out of GPU memory); camera counted as missing"
        in text
    )
    assert "infant01/s1/rec01/keypoints/sam3d-sim/cam02.npz" in text
    assert "model sam3d-sim has no output for camera cam03" in text
    assert "rec02/keypoints/sapiens/cam04.npz: reference keypoint file not found" in text
    assert "infant02/s1/rec02: no valid frames" in text
    problems = pd.read_csv(out / "problems.csv")
    # one warning line per problem; the skipped training session is a row and no warning (single-camera
    # by design); sapiens-as-a-model misses cam04 too, crashy misses cam02 in the 3 scored recordings
    assert len(problems) == 6 + 3 and len(lines) == len(problems) - 1
    assert "(a training session)" in problems.problem.iloc[0] and "cameras skipped" not in text
    per_rec = pd.read_csv(out / "per_recording.csv")
    cov = pd.read_csv(out / "coverage.csv").set_index(["model", "subject", "recording"])
    assert cov.loc[("sam3d-sim", "infant01", "rec01"), "cameras_with_output"] == 3
    assert cov.loc[("sam3d-sim", "infant02", "rec01"), "cameras_with_output"] == 3
    # the skipped recording is absent; the others are scored with the gap in n
    assert set(zip(per_rec.subject, per_rec.recording)) == {
        ("infant01", "rec01"),
        ("infant01", "rec02"),
        ("infant02", "rec01"),
    }
    pa = (
        per_rec[(per_rec.model == "sam3d-sim") & (per_rec.metric == "pa_mpjpe_core11_mm")]
        .set_index(["subject", "recording"])
        .n
    )
    assert pa[("infant01", "rec01")] == 3 * 6 and pa[("infant02", "rec01")] == 3 * 6
    assert pa[("infant01", "rec02")] == 4 * 6  # the reference still triangulates from 3 cameras
    assert (per_rec.groupby("model").value.count() > 0).all()
    # a rerun resumes the clean results, retries the crashed model and lists the same problems
    ev2 = run_evaluation(broken_cohort, models, out, progress=False, warn=lambda s: None)
    assert all(
        o.results["sam3d-sim"].from_cache and not o.results["crashy"].from_cache
        for o in ev2.outcomes
        if not o.skipped
    )
    again = pd.read_csv(out / "problems.csv")
    pd.testing.assert_frame_equal(
        again.sort_values("problem").reset_index(drop=True),
        problems.sort_values("problem").reset_index(drop=True),
    )


def test_run_level_errors_are_input_errors(cohort_dir, tmp_path):
    with pytest.raises(InputError, match="cohort directory not found"):
        run_evaluation(tmp_path / "nope", ["keypoints:sapiens"], tmp_path / "o", progress=False)
    with pytest.raises(InputError, match="unknown model spec"):
        run_evaluation(cohort_dir, ["definitely-not-a-model"], tmp_path / "o", progress=False)
    with pytest.raises(InputError, match="two models are labelled"):
        run_evaluation(
            cohort_dir, ["keypoints:sapiens", "sapiens=keypoints:offset3"], tmp_path / "o", progress=False
        )


def test_cli_evaluate_exit_codes(cohort_dir, tmp_path, capsys):
    from mvbench.cli import main

    out = tmp_path / "cli"
    rc = main(
        [
            "evaluate",
            str(cohort_dir),
            "--model",
            "keypoints:sapiens",
            "--model",
            "base=keypoints:sam3d-sim",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    assert set(pd.read_csv(out / "summary.csv").model) == {"sapiens", "base"}
    assert main(["evaluate", str(cohort_dir), "--model", "nope:nope", "--out", str(out)]) == 2
    assert "unknown model spec 'nope:nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_dask_local_cluster_matches_in_process(cohort_dir, main_run, tmp_path):
    _, out_ref = main_run
    out = tmp_path / "dask"
    run_evaluation(
        cohort_dir,
        ["keypoints:sapiens", RIGID, "keypoints:offset3"],
        out,
        EvalOptions(workers=2),
        progress=False,
        warn=lambda s: None,
    )
    a = pd.read_csv(out / "per_recording.csv")
    b = pd.read_csv(out_ref / "per_recording.csv")
    b = b[b.model.isin(a.model.unique())].reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-9)


def test_noisy_reference_agrees_with_ground_truth(tmp_path):
    """With 2 px detection noise and dropped detections (no gross outliers), the harness's PA-MPJPE
    of the simulated model against the robust reference is close to its PA-MPJPE against the true
    3D, computed directly from the ground-truth file."""
    from mvbench.layouts import joint_set
    from mvbench.metrics import pa_mpjpe
    from mvbench.synth import SynthConfig, write_cohort

    cohort = write_cohort(
        tmp_path / "c",
        SynthConfig(
            subjects=2,
            train_subjects=0,
            recordings_per_session=2,
            frames=120,
            cameras=4,
            noise_px=2.0,
            outlier_rate=0.0,
            drop_rate=0.05,
            seed=11,
        ),
    )
    ev = run_evaluation(
        cohort.path, ["keypoints:sam3d-sim", RIGID], tmp_path / "out", progress=False, warn=lambda s: None
    )
    per_inf = pd.read_csv(tmp_path / "out" / "per_infant.csv").set_index(["model", "subject", "metric"])
    core = joint_set("core11", "mhr70")
    for subj in cohort.subjects:
        recs = [r for r in subj.recordings if len(r.session.cameras) > 1]
        if not recs:
            continue
        errs = []
        for rec in recs:
            rig = rec.session.rig()
            gt = load_ground_truth(rec.ground_truth_path)
            keep = gt["frame_index"] % 10 == 0
            truth = rig.world_to_camera(gt["keypoints_3d"][keep][:, core])  # [C, T, 11, 3]
            pred = np.stack([rec.load("sam3d-sim", c).keypoints_3d[keep][:, core] for c in rig.names])
            errs.append(pa_mpjpe(pred.reshape(-1, 11, 3), truth.reshape(-1, 11, 3))[0])
        truth_err = np.nanmean(np.concatenate(errs))
        got = per_inf.loc[("sam3d-sim", subj.name, "pa_mpjpe_core11_mm"), "value"]
        assert abs(got - truth_err) < 0.1 * truth_err, (subj.name, got, truth_err)
        assert (
            per_inf.loc[("rigid", subj.name, "pa_mpjpe_core11_mm"), "value"] < 0.3 * truth_err
        )  # reference noise only
    assert ev.n_references_built == 4


@pytest.mark.slow
def test_existing_dask_scheduler(cohort_dir, main_run, tmp_path):
    from dask.distributed import LocalCluster

    _, out_ref = main_run
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        ev = run_evaluation(
            cohort_dir,
            ["keypoints:offset3"],
            tmp_path / "o",
            EvalOptions(scheduler=cluster.scheduler_address),
            progress=False,
            warn=lambda s: None,
        )
    assert ev.n_references_built == 4
    a = pd.read_csv(tmp_path / "o" / "per_infant.csv")
    b = pd.read_csv(out_ref / "per_infant.csv")
    pd.testing.assert_frame_equal(
        a, b[b.model == "offset3"].reset_index(drop=True), check_exact=False, rtol=1e-9
    )


def test_sampling_and_alignment():
    from mvbench.evaluate.sampling import sampled_frames, stack_cameras

    frames = sampled_frames([np.arange(3, 45), np.array([0, 50, 51]), None], stride=10)
    assert frames.tolist() == [0, 10, 20, 30, 40, 50]
    a = KeypointSet(np.full((3, 17, 3), 1.0, np.float32), np.array([10, 11, 40]), "coco17")
    b = KeypointSet(
        np.full((1, 17, 3), 2.0, np.float32),
        np.array([50]),
        "coco17",
        keypoints_3d=np.full((1, 17, 3), 7.0, np.float32),
    )
    kp2d, kp3d = stack_cameras([a, None, b], frames, "coco17")
    assert kp2d.shape == (3, 6, 17, 3) and kp3d.shape == (3, 6, 17, 3)
    assert np.isfinite(kp2d[0, :, 0, 0]).tolist() == [False, True, False, False, True, False]
    assert (
        np.isnan(kp2d[1]).all()
        and kp2d[2, 5, 0, 0] == 2.0
        and np.isnan(kp3d[0]).all()
        and kp3d[2, 5, 0, 0] == 7.0
    )


def test_per_camera_table_singles_out_the_camera_that_disagrees(cohort_dir, tmp_path):
    out = tmp_path / "pc"
    run_evaluation(cohort_dir, [f"module:{HERE}:one_camera_off"], out, progress=False, warn=lambda s: None)
    df = pd.read_csv(out / "per_camera.csv")
    assert list(df.columns) == [
        "model",
        "subject",
        "session",
        "camera",
        "reproj_px",
        "gc5",
        "gc10",
        "n_gated",
        "n_reprojected",
    ]
    cohort = load_cohort(cohort_dir)
    heldout = [s for s in cohort.sessions if len(s.cameras) > 1]
    assert len(df) == sum(len(s.cameras) for s in heldout)  # one row per session × camera
    for s in heldout:
        sub = df[(df.subject == s.subject) & (df.session == s.name)].set_index("camera")
        frames = sum(len(range(0, 60, 10)) for _ in s.recordings)
        assert (sub.n_gated == frames * 70).all()  # every truth keypoint has confidence 1 > 0.5
        assert (sub.n_reprojected == sub.n_gated).all()
        off = sub.loc["cam03"]
        others = sub.drop(index="cam03")
        # the published reference (the default) shares a 12 px shift among 4 cameras: the shifted
        # one comes out at ~8.3 px, the others at 2.7-4.8 px (with --refine it would stand out more)
        assert off.reproj_px > 7.0 and off.reproj_px > 1.5 * others.reproj_px.max()
        assert off.gc5 < others.gc5.min()


def test_pck_against_the_reference_itself_counts_as_the_distance_path_does():
    """pck_sums skips the distances when the prediction is the reference's own pixels; its counts
    equal pck_counts' on the same arrays, and one moved pixel sends it down the distance path."""
    from mvbench.evaluate.score import PCK_METRICS, ScoreParams, pck_sums
    from mvbench.layouts import get_layout
    from mvbench.metrics.pck import pck_counts

    rng = np.random.default_rng(3)
    ref = np.concatenate([rng.uniform(0, 1000, (3, 20, 308, 2)), rng.uniform(0, 1, (3, 20, 308, 1))], -1)
    ref = ref.astype(np.float32)
    ref[rng.random(ref.shape[:3]) < 0.1, :2] = np.nan
    ref[0, 0, 0, 2] = np.float32(0.3)  # on the gate
    params = ScoreParams()
    got = pck_sums(ref.copy(), "goliath308", ref, "goliath308", params)
    hits, counted = pck_counts(ref, ref, [2.0, 5.0, 10.0], conf_gate=params.ref_conf_gate)
    lay = get_layout("goliath308")
    for m in PCK_METRICS:
        r, group = int(m[3:].split("_")[0]), m.split("_")[1]
        cols = joint_set(group, lay)
        n = int(counted[cols].sum())
        assert got[m] == (float(hits[[2, 5, 10].index(r), cols].sum() / n) * n, n)
        assert got[m][0] == n  # every counted point hits
    ref2 = ref.copy()
    ref2[1, 2, 5] = [100.0, 100.0, 1.0]  # a counted body point …
    moved = ref2.copy()
    moved[1, 2, 5, :2] = [103.0, 100.0]  # … predicted 3 px off: a PCK@2 miss, a PCK@5 hit
    other = pck_sums(moved, "goliath308", ref2, "goliath308", params)
    base = pck_sums(ref2.copy(), "goliath308", ref2, "goliath308", params)
    assert other["pck2_body"][1] == base["pck2_body"][1] and other["pck2_body"][0] == base["pck2_body"][0] - 1
    assert other["pck5_body"] == base["pck5_body"]
