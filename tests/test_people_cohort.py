"""The synthetic caregiver cohort end to end: with a caregiver in every recording (larger, more
confidently detected, in and out of views, touching and hiding the infant), the reference and every
model's scores are those of the same files without the caregiver's detections."""

import shutil

import numpy as np
import pandas as pd
import pytest

from mvbench.cohort import load_cohort
from mvbench.evaluate import run_evaluation
from mvbench.evaluate.reference import cache_path, read_cached_reference
from mvbench.keypoints import write_keypoints
from mvbench.synth import SynthConfig, load_ground_truth, write_cohort

MODELS = ["keypoints:sapiens", "keypoints:sam3d-sim"]


def _infant_only(src, dst):
    """``src`` with every keypoint file reduced to the infant's slot (the ground-truth identity):
    the caregiver's detections gone, the infant's own (occluded, missed) as they are."""
    shutil.copytree(src, dst)
    for rec in load_cohort(dst).recordings:
        gt = np.load(rec.ground_truth_path)
        for source in ("sapiens", "sam3d-sim"):
            for c, cam in enumerate(rec.session.cameras):
                kp = rec.load(source, cam)
                if kp.multi:
                    infant = gt[f"identity_{source}"][c] == 0
                    write_keypoints(
                        rec.keypoint_path(source, cam),
                        kp.select_people(np.where(infant.any(-1), infant.argmax(-1), -1)),
                    )


def _reference_errors(root):
    """Per point of the evaluated references (70 body joints): distance to the infant's and to the
    caregiver's ground truth, mm."""
    to_infant, to_carer = [], []
    for rec in load_cohort(root).recordings:
        ref = read_cached_reference(cache_path(root / "eval" / "cache", rec))
        gt = load_ground_truth(rec.ground_truth_path)
        pos = np.searchsorted(gt["frame_index"], ref.frame_index)
        pts = ref.points[:, :70]
        to_infant.append(np.linalg.norm(pts - gt["keypoints_3d"][pos][:, :70], axis=-1).ravel())
        if "caregiver_keypoints_3d" in gt:
            to_carer.append(np.linalg.norm(pts - gt["caregiver_keypoints_3d"][pos][:, :70], axis=-1).ravel())
    return np.concatenate(to_infant), (np.concatenate(to_carer) if to_carer else None)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("caregiver_cohort")
    cfg = dict(subjects=2, train_subjects=0, recordings_per_session=2, frames=150, cameras=6, seed=3)
    write_cohort(root / "with", SynthConfig(**cfg, caregiver=1.0))
    _infant_only(root / "with", root / "infant_only")
    out = {}
    for name in ("with", "infant_only"):
        ev = run_evaluation(
            root / name, MODELS, root / name / "eval", progress=False, warn=lambda _line: None
        )
        out[name] = (ev, pd.read_csv(root / name / "eval" / "per_recording.csv"))
    return root, out


def test_the_caregiver_is_in_the_files(runs):
    root, _ = runs
    rec = load_cohort(root / "with").recordings[0]
    kp = rec.load("sapiens", rec.session.cameras[0])
    assert kp.multi and kp.n_people == 2
    ident = np.load(rec.ground_truth_path)["identity_sapiens"]
    assert (ident == 1).any() and (ident[:, 1:, 0] != ident[:, :-1, 0]).any()  # slot order varies


def test_reference_follows_the_infant(runs):
    root, _ = runs
    err, to_carer = _reference_errors(root / "with")
    base, _ = _reference_errors(root / "infant_only")
    ok = np.isfinite(err)
    assert np.median(err[ok]) <= 1.10 * np.median(base[np.isfinite(base)])
    assert np.mean(to_carer[ok] < err[ok]) <= 0.01
    assert ok.sum() >= 0.99 * np.isfinite(base).sum()


def test_models_scores_as_without_the_caregiver(runs):
    _, out = runs
    with_, without = (out[k][1].groupby(["model", "metric"])["value"].mean() for k in ("with", "infant_only"))
    both = with_.dropna().index.intersection(without.dropna().index)
    assert len(both) >= 15
    for key in both:
        assert with_[key] == pytest.approx(without[key], rel=0.05), key


def test_identity_is_reported(runs):
    root, out = runs
    ident = pd.read_csv(root / "with" / "eval" / "identity.csv").set_index("model")
    # the caregiver is detected more confidently: a model's own first choice is often the caregiver
    assert ident.loc["sam3d-sim", "identity_error_share"] > 0.2
    assert 0.02 < ident.loc["sapiens", "missed_share"] < 0.12  # the infant missed as a whole (~6 %)
    assert ident["several_people"].all()
    clean = pd.read_csv(root / "infant_only" / "eval" / "identity.csv").set_index("model")
    # one person per file: only where the match could not confirm a heavily hidden infant
    assert (clean["identity_errors"] <= 0.01 * clean["detected"]).all() and not clean["several_people"].any()
