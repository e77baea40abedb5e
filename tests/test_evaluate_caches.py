"""The evaluation's on-disk reference cache (in its compact form) gives back exactly what it was
built from, still reads the earlier reference form, and never serves a changed input; the camera
stack equals a per-frame placement."""

from __future__ import annotations

import json

import numpy as np

from mvbench import KeypointSet, io
from mvbench.evaluate.reference import (
    ReferenceParams,
    cache_path,
    load_or_build_reference,
    read_cached_reference,
    reference_key,
)
from mvbench.evaluate.sampling import stack_cameras


def test_reference_cache_round_trip_and_the_earlier_form(small_cohort, tmp_path):
    rec = small_cohort.recordings[0]
    rig, params = rec.session.rig(), ReferenceParams()
    built = load_or_build_reference(rec, rig, params, tmp_path)
    assert not built.from_cache and np.isfinite(built.points).any()
    path = cache_path(tmp_path, rec)
    back = load_or_build_reference(rec, rig, params, tmp_path)
    assert back.from_cache
    for name in ("frame_index", "points", "confidence", "n_cameras"):
        np.testing.assert_array_equal(getattr(back, name), getattr(built, name))
        assert getattr(back, name).dtype == getattr(built, name).dtype
    assert back.layout == built.layout and back.problems == built.problems
    with np.load(path) as z:  # only the triangulated joints are stored, uncompressed
        assert z["points_at"].shape[1] == 70 and "points" not in z
    # a file of the earlier form (full layout, compressed) is still served
    key = reference_key(rec, params)
    io.save_npz(
        path,
        key=np.array(key),
        frame_index=built.frame_index,
        layout=np.array(built.layout),
        points=built.points,
        confidence=built.confidence,
        n_cameras=built.n_cameras,
        problems=np.array(json.dumps(built.problems)),
    )
    old = load_or_build_reference(rec, rig, params, tmp_path)
    assert old.from_cache
    np.testing.assert_array_equal(old.points, built.points)
    np.testing.assert_array_equal(old.n_cameras, built.n_cameras)
    assert read_cached_reference(path).key == key
    path.write_bytes(b"not a zip")
    assert read_cached_reference(path) is None
    assert not load_or_build_reference(rec, rig, params, tmp_path).from_cache  # rebuilt


def test_stack_cameras_places_every_frame():
    rng = np.random.default_rng(0)
    frames = np.arange(0, 100, 10)
    a = KeypointSet(
        rng.normal(size=(10, 70, 3)).astype(np.float32),
        frames.copy(),
        "mhr70",
        keypoints_3d=rng.normal(size=(10, 70, 3)).astype(np.float32),
    )
    b = KeypointSet(rng.normal(size=(4, 70, 3)).astype(np.float32), np.array([10, 30, 35, 90]), "mhr70")
    kp2d, kp3d = stack_cameras([a, None, b], frames, "mhr70")
    np.testing.assert_array_equal(kp2d[0], a.keypoints)
    np.testing.assert_array_equal(kp3d[0], a.keypoints_3d)
    assert np.isnan(kp2d[1]).all() and np.isnan(kp3d[1]).all() and np.isnan(kp3d[2]).all()
    for j, f in enumerate(frames):
        row = np.flatnonzero(b.frame_index == f)
        if row.size:
            np.testing.assert_array_equal(kp2d[2, j], b.keypoints[row[0]])
        else:
            assert np.isnan(kp2d[2, j]).all()
    assert stack_cameras([b], frames, "mhr70")[1] is None
