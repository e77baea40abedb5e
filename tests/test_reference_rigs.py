"""The reference on a rig whose calibration disagrees with the detections (issue 18): the default is
the published method, equal to an independent per-point implementation, and ``mvbench triangulate``
names the camera at fault."""

from __future__ import annotations

import numpy as np
import pytest

from mvbench import read_rig, write_rig
from mvbench.camera import Rig
from mvbench.rotations import rotvec_to_matrix
from mvbench.cohort import load_cohort

from helpers import reference_published, triangulate_weighted


@pytest.fixture(scope="module")
def biased_cohort(tmp_path_factory):
    """One 4-camera session, noisy detections with outliers and drops, and a calibration in which
    camera 3 is rotated by 0.5° (≈ 12 px at f ≈ 1400 px) against the one the detections came from."""
    from mvbench.synth import SynthConfig, write_cohort

    root = tmp_path_factory.mktemp("biased")
    cfg = SynthConfig(
        subjects=1,
        train_subjects=0,
        recordings_per_session=1,
        frames=40,
        cameras=4,
        noise_px=2.0,
        outlier_rate=0.03,
        drop_rate=0.05,
        seed=11,
    )
    cohort = write_cohort(root, cfg, overwrite=True)
    session = cohort.recordings[0].session
    rig = read_rig(session.calibration_path)
    cams = list(rig.cameras)
    dR = rotvec_to_matrix(np.array([0.0, np.deg2rad(0.5), 0.0]))
    cams[2] = cams[2].replace(R=dR @ cams[2].R, t=dR @ cams[2].t)  # turned about its own centre
    write_rig(Rig(cams), session.calibration_path)
    return root


def test_default_reference_is_the_published_method(biased_cohort, tmp_path):
    from mvbench.evaluate import run_evaluation
    from mvbench.evaluate.reference import (
        ReferenceParams,
        cache_path,
        read_cached_reference,
        read_reference_2d,
    )
    from mvbench.layouts import joint_set

    out = tmp_path / "eval"
    ev = run_evaluation(biased_cohort, ["keypoints:sapiens"], out, progress=False, warn=lambda s: None)
    assert ev.n_references_built == 1
    rec = load_cohort(biased_cohort).recordings[0]
    rig = rec.session.rig()
    params = ReferenceParams()
    kp2d, frames, layout, _, _, _ = read_reference_2d(rec, params)
    ref_pts = read_cached_reference(cache_path(out / "cache", rec)).points.astype(np.float64)
    joints = joint_set(params.joints, layout)
    C, T, J = kp2d.shape[0], len(frames), len(joints)
    mine, _ = reference_published(rig, kp2d[:, :, joints].reshape(C, T * J, 3))
    got = ref_pts[:, joints].reshape(T * J, 3)
    np.testing.assert_array_equal(np.isnan(got).any(-1), np.isnan(mine).any(-1))
    d = np.linalg.norm(got - mine, axis=-1)
    d = d[np.isfinite(d)]
    assert d.size > 100
    # the cache stores float32 (~1e-5 relative: ≤ ~0.03 mm at 2 m)
    assert np.median(d) <= 0.1 and np.percentile(d, 99) <= 0.5
    assert "robust published" in (out / "summary.md").read_text()


def test_triangulate_names_the_perturbed_camera(biased_cohort, capsys):
    import pandas as pd

    from mvbench.cli import main

    rec = load_cohort(biased_cohort).recordings[0]
    names = rec.session.cameras
    assert main(["triangulate", str(rec.path), "--source", "sapiens"]) == 0
    text = capsys.readouterr().out
    flagged = [line for line in text.splitlines() if "recalibrating" in line]
    assert len(flagged) == 1 and f"camera {names[2]}:" in flagged[0]
    assert (
        "never detected by sapiens (not counted)" not in text
    )  # goliath's face is produced by the synth source
    diag = pd.read_csv(rec.path / "triangulated" / "sapiens.cameras.csv")
    assert list(diag.camera) == names
    assert diag.loo_bias_px.idxmax() == 2 and diag.loo_bias_px[2] > 8.0
    assert (diag.n_used > 0).all() and (diag.n_gated >= 0).all()
    assert np.all(np.isnan(diag.sigma_px))  # published method: no pixel scale
    # the opt-in refinement with the adaptive scale keeps the biased camera (it is not an outlier)
    assert main(["triangulate", str(rec.path), "--source", "sapiens", "--refine", "--force"]) == 0
    diag = pd.read_csv(rec.path / "triangulated" / "sapiens.cameras.csv")
    assert np.all(np.isfinite(diag.sigma_px)) and np.all(diag.sigma_px >= 3.0)
    assert abs(diag.mean_weight[2] - diag.mean_weight.drop(2).mean()) < 0.05  # not collapsed onto the others


# ---- the adaptive refinement on the three synthetic cases (benchmarks/refinement.py, smaller) ----


def _case(outliers, biased):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from refinement import BIASED, make_case

    from mvbench.triangulation import triangulate

    rig, X, kp, out = make_case(4000, outliers, biased)

    def err(tri):
        return np.nanmean(np.linalg.norm(tri.points - X, axis=-1))

    pub, ada = triangulate(rig, kp), triangulate(rig, kp, refine=True)
    oracle = triangulate_weighted(rig, kp, (~out).astype(float))
    return err(pub), err(ada), err(oracle), ada, BIASED


def test_refinement_case_a_gross_outliers():
    pub, ada, oracle, _, _ = _case(True, False)
    assert ada <= 1.15 * oracle and ada < 0.75 * pub


def test_refinement_case_b_biased_cameras_are_not_outliers():
    pub, ada, _, tri, biased = _case(False, True)
    assert ada <= 1.01 * pub  # the published weights times pixel weights ≈ 1 on these inliers
    w = tri.weights
    others = np.delete(w, list(biased), axis=0)
    assert w[list(biased)].mean() > 0.9 and abs(w[list(biased)].mean() - others.mean()) < 0.05


def test_refinement_case_c_both():
    pub, ada, oracle, _, _ = _case(True, True)
    assert ada <= 0.95 * pub and ada <= 1.15 * oracle
