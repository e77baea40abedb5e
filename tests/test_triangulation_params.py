"""TriangulationParams (descriptions, file metadata, the one set of defaults) and
triangulate_recordings, the library side of ``mvbench triangulate``."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from helpers import make_rig, npz_arrays, observe, run_cli, write_session
from mvbench.triangulation import (
    SessionOptions,
    TriangulationParams,
    read_triangulation,
    triangulate,
    triangulate_recordings,
    write_triangulation,
)

PUBLISHED = "robust published (σ 150 mm, gate 0.5, homogeneous DLT)"
DESCRIPTIONS = [
    (TriangulationParams(), PUBLISHED),
    (TriangulationParams(method="dlt", conf_gate=0.3), "confidence-weighted DLT (gate 0.3, homogeneous DLT)"),
    (
        TriangulationParams(method="dlt", refine=True, solve="inhomogeneous"),
        "confidence-weighted DLT (gate 0.5, inhomogeneous DLT)",
    ),
    (
        TriangulationParams(sigma_mm=120.0, conf_gate=0.4, solve="inhomogeneous"),
        "robust published (σ 120 mm, gate 0.4, inhomogeneous DLT)",
    ),
    (
        TriangulationParams(refine=True),
        "robust + pixel refinement (σ 150 mm, gate 0.5, homogeneous DLT; "
        "σ_px adaptive per camera (k 8, floor 3 px), 2 rounds)",
    ),
    (
        TriangulationParams(refine=True, sigma_px=10.0, refine_iters=3),
        "robust + pixel refinement (σ 150 mm, gate 0.5, homogeneous DLT; σ_px 10 px fixed, 3 rounds)",
    ),
]


@pytest.mark.parametrize("params, text", DESCRIPTIONS)
def test_describe_names_the_method_and_its_settings(params, text):
    assert params.describe() == text


def test_published_defaults_are_the_evaluations():
    from mvbench.evaluate.reference import ReferenceParams
    from mvbench.evaluate.score import ScoreParams

    assert ReferenceParams().triangulation == TriangulationParams() and ReferenceParams().method == PUBLISHED
    assert ScoreParams().triangulation == TriangulationParams()
    ref = ReferenceParams(refine=True, sigma_mm=100.0, conf_gate=0.6).triangulation
    assert ref == TriangulationParams(sigma_mm=100.0, conf_gate=0.6, refine=True)


def test_to_meta_writes_the_file_members_in_order():
    meta = TriangulationParams(method="dlt", refine=True, refine_iters=5).to_meta(np.full(3, np.nan))
    assert list(meta) == ["method", "sigma_mm", "conf_gate", "refine", "sigma_px", "refine_iters", "solve"]
    assert meta["refine"] is False and meta["refine_iters"] == 0  # no refinement ran
    meta = TriangulationParams(sigma_mm=100, refine=True).to_meta([4.0, 5.0])
    assert isinstance(meta["sigma_mm"], float) and meta["refine"] is True and meta["refine_iters"] == 2
    np.testing.assert_array_equal(meta["sigma_px"], [4.0, 5.0])


@pytest.mark.parametrize("params", [p for p, _ in DESCRIPTIONS[:2]] + [p for p, _ in DESCRIPTIONS[3:]])
def test_meta_round_trips_through_a_file(tmp_path, params):
    rig = make_rig(3, seed=5)
    X = np.random.default_rng(0).normal(0, 300, (4, 5, 3))
    kp = observe(rig, X, noise_px=1.0)
    tri = triangulate(rig, kp, params)
    path = tmp_path / "t.npz"
    write_triangulation(path, tri, np.arange(4), "coco17", rig.names, params, settings=params.describe())
    _, meta = read_triangulation(path)
    assert TriangulationParams.from_meta(meta) == params
    assert TriangulationParams.from_meta(params.to_meta(meta["sigma_px"])) == params  # no settings line
    # settings without effect are not recorded: they come back as the defaults
    assert TriangulationParams.from_meta(
        TriangulationParams(method="dlt", refine=True, sigma_px=3.0).to_meta(np.full(3, np.nan))
    ) == TriangulationParams(method="dlt")


def test_an_adaptive_scale_equal_in_every_camera_stays_adaptive():
    adaptive = TriangulationParams(refine=True)
    meta = {**adaptive.to_meta(np.full(3, 3.0)), "settings": f"{adaptive.describe()}; stride 1"}
    assert TriangulationParams.from_meta(meta) == adaptive
    with pytest.raises(ValueError, match="no solve"):
        TriangulationParams.from_meta({k: v for k, v in meta.items() if k != "solve"})


def test_triangulate_takes_params_or_their_fields():
    rig = make_rig(4, seed=9)
    X = np.random.default_rng(1).normal(0, 300, (6, 5, 3))
    kp = observe(rig, X, noise_px=2.0)
    kp[..., 2] = np.random.default_rng(2).uniform(0.2, 1.0, kp.shape[:-1])
    for fields in (dict(method="dlt", conf_gate=0.4), dict(refine=True, sigma_px=8.0), dict(sigma_mm=60.0)):
        a = triangulate(rig, kp, TriangulationParams(**fields))
        b = triangulate(rig, kp, **fields)
        c = triangulate(
            rig,
            kp,
            TriangulationParams(method="dlt", sigma_mm=1.0),
            **{"method": "robust", "sigma_mm": 150.0, **fields},
        )
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.points, c.points)
    assert not np.array_equal(triangulate(rig, kp, conf_gate=0.6).points, triangulate(rig, kp).points)
    with pytest.raises(TypeError, match="TriangulationParams"):
        triangulate(rig, kp, "dlt")
    with pytest.raises(ValueError, match="method must be one of"):
        triangulate(rig, kp, method="median")


def test_triangulate_recordings_writes_what_the_cli_writes(tmp_path):
    rig = make_rig(3, seed=60, dist=(-0.1, 0.01, 0, 0, 0))
    rng = np.random.default_rng(3)
    X = rng.normal(0, 200, (30, 17, 3))
    sess = write_session(tmp_path / "cli", rig, X, [np.r_[0:12, 13:30]] * 3)
    py = tmp_path / "py" / "infant01" / "s1"
    shutil.copytree(sess, py)
    args = ["--refine", "--stride", "2", "--temporal", "5"]
    assert run_cli(["triangulate", str(sess), "--source", "sapiens", *args]) == 0
    params = TriangulationParams(refine=True)
    seen = []
    run = triangulate_recordings(
        py, "sapiens", params, SessionOptions(stride=2, temporal_hz=5.0), on_recording=seen.append
    )
    assert [r.recording for r in run.recordings] == ["infant01/s1/rec01"] and seen == run.recordings
    done = run.recordings[0]
    cli_file = sess / "rec01" / "triangulated" / "sapiens.npz"
    want, got = npz_arrays(cli_file), npz_arrays(done.path)
    assert list(got) == list(want)
    for k in want:
        assert got[k].dtype == want[k].dtype and got[k].tobytes() == want[k].tobytes(), k
    assert done.cameras_csv.read_text() == cli_file.with_name("sapiens.cameras.csv").read_text()
    assert TriangulationParams.from_meta(read_triangulation(done.path)[1]) == params
    assert done.settings == str(want["settings"])
    assert done.summary.startswith(
        f"infant01/s1/rec01: 15 frames × 17 keypoints, {done.counts.points:,} points at "
    )
    assert done.summary.endswith(f"→ {done.path}") and params.describe() in done.summary
    np.testing.assert_array_equal(done.triangulation.points, want["points"])
    # made with other settings: refused before anything is written, unless forced
    from mvbench.errors import InputError

    with pytest.raises(InputError, match="made with other settings"):
        triangulate_recordings(py, "sapiens", TriangulationParams(), SessionOptions(stride=2))
    with pytest.raises(InputError, match="--sigma-mm must be > 0 mm"):
        triangulate_recordings(py, "sapiens", TriangulationParams(sigma_mm=0.0))
    assert npz_arrays(done.path)["settings"] == want["settings"]
