"""Loader invariants: stride, runs of adjacent frames, per-recording cap, interleaving, subject
split without leakage, determinism and resumable state."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from distill.sampling import RecordingFrames, Schedule, split_subjects, strided_blocks


def _recs(n_subj=5, recs_per=2, frames=200, cams=("cam01",)):
    out = []
    for s in range(n_subj):
        for r in range(recs_per):
            out.append(RecordingFrames(f"s{s}/a/r{r}", f"s{s}", {c: np.arange(frames) for c in cams}))
    return out


def _draw(sched, n, accept=True):
    out = []
    for _ in range(n):
        rec, cam, f = sched.next()
        if accept:
            sched.accept(rec)
        out.append((rec, cam, f))
    return out


def test_stride_runs_and_cap():
    recs = _recs()
    sched = Schedule(recs, stride=10, run_length=4, cap=12, interleave=3, seed=0)
    draws = _draw(sched, 10 * 12)  # exactly one epoch: 10 recordings × cap
    assert all(f % 10 == 0 for _, _, f in draws)
    per_rec = {}
    for rec, cam, f in draws:
        per_rec.setdefault(rec, []).append(f)
    assert sorted(per_rec) == list(range(10))
    assert all(len(v) == 12 for v in per_rec.values())  # cap reached, never exceeded
    for frames in per_rec.values():  # runs of 4 adjacent strided frames
        runs = np.array(frames).reshape(-1, 4)
        assert np.all(np.diff(runs, axis=1) == 10)
        assert len(set(frames)) == len(frames)  # no frame twice within an epoch
    assert sched.epoch == 0
    _draw(sched, 1)
    assert sched.epoch == 1


def test_consecutive_samples_rotate_recordings_and_subjects():
    sched = Schedule(_recs(), stride=10, run_length=4, cap=40, interleave=4, seed=3)
    draws = _draw(sched, 200)
    recs = [r for r, _, _ in draws]
    assert all(a != b for a, b in zip(recs, recs[1:]))
    subj = [r // 2 for r in recs]
    assert np.mean([a != b for a, b in zip(subj, subj[1:])]) > 0.95


def test_rejected_frames_do_not_count_toward_the_cap():
    sched = Schedule(_recs(1, 1), stride=10, run_length=2, cap=3, interleave=1, seed=0)
    draws = _draw(sched, 8, accept=False)
    assert len({f for _, _, f in draws}) == 8  # never set aside: nothing accepted


def test_blocks_break_at_gaps():
    frames = {"c": np.r_[np.arange(0, 50), np.arange(70, 100)]}
    blocks = strided_blocks(frames, 10, 3)
    assert [b for _, b in blocks] == [[0, 10, 20], [30, 40], [70, 80, 90]]


def test_deterministic_and_resumable():
    a = Schedule(_recs(), 10, 4, 12, 3, seed=5)
    b = Schedule(_recs(), 10, 4, 12, 3, seed=5)
    assert _draw(a, 50) == _draw(b, 50)
    state = json.loads(json.dumps(a.state_dict()))  # survives JSON (checkpoints)
    rest = _draw(a, 100)
    c = Schedule(_recs(), 10, 4, 12, 3, seed=5)
    c.load_state_dict(state)
    assert _draw(c, 100) == rest
    assert _draw(Schedule(_recs(), 10, 4, 12, 3, seed=6), 50) != _draw(
        Schedule(_recs(), 10, 4, 12, 3, seed=5), 50
    )


def test_subject_split():
    subjects = [f"s{i:02d}" for i in range(25)]
    train, val = split_subjects(subjects, 0.1, seed=0)
    assert len(val) == 2 and not set(train) & set(val) and sorted(train + val) == subjects
    assert split_subjects(subjects[::-1], 0.1, seed=0) == (train, val)  # order-independent
    assert len(split_subjects(subjects[:3], 0.1, seed=0)[1]) == 1  # at least one
    assert split_subjects(["only"], 0.1, seed=0) == (["only"], [])


# ---- the online loader over a synthetic cohort ------------------------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    from distill import components
    from distill.demo import demo_config
    from mvbench.cohort import load_cohort
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("cohort")
    write_cohort(
        path,
        SynthConfig(subjects=1, train_subjects=4, frames=80, cameras=2, recordings_per_session=1, seed=2),
        overwrite=True,
    )
    cfg = demo_config(
        path,
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        loader={"run_length": 2, "recording_cap": 5, "interleave": 2},
        features={"token_dim": 32, "hidden": 32},
    ).absolute()
    rig = components.student_rig(30.0)
    return cfg, load_cohort(path), rig


def _loader(small, teacher=None):
    from distill import components
    from distill.loader import OnlineLoader

    cfg, cohort, rig = small
    return OnlineLoader(
        cfg, cohort, teacher or components.make_teacher(cfg), components.make_features(cfg, rig)
    )


def test_online_loader_split_stride_determinism_and_state(small):
    a, b = _loader(small), _loader(small)
    assert len(a.val_subjects) == 1 and not set(a.val_subjects) & set(a.train_subjects)
    assert all(s.startswith("train") for s in a.train_subjects)  # held-out infants never trained on
    x = a.next_batch(6)
    assert [m for m in x["meta"]] == [m for m in b.next_batch(6)["meta"]]
    subjects = {m[0].split("/")[0] for m in x["meta"]}
    assert subjects <= set(a.train_subjects) and all(m[2] % 10 == 0 for m in x["meta"])
    assert x["tokens"].shape == (6, 32) and x["depth"].shape == (6, 32, 24) and x["K"].shape == (6, 3, 3)
    # each crop's image centre: the calibration's (W/2, H/2) through the crop's affine map K·K_full⁻¹
    cohort = small[1]
    sizes = [cohort.subject(k.split("/")[0]).recordings[0].session.rig()[cam].size for k, cam, _ in x["meta"]]
    A = x["K"].astype(np.float64) @ np.linalg.inv(x["K_full"].astype(np.float64))
    want = np.einsum("bij,bj->bi", A, [[w / 2, h / 2, 1.0] for w, h in sizes])[:, :2]
    assert x["image_centre"].shape == (6, 2)
    np.testing.assert_allclose(x["image_centre"], want, atol=1e-3)
    assert np.abs(x["image_centre"] - x["K"][:, :2, 2]).max() > 0.01  # not the crop's principal point
    val = a.validation_batches(1, 2)
    assert val and {m[0].split("/")[0] for v in val for m in v["meta"]} <= set(a.val_subjects)
    state = json.loads(json.dumps(a.state_dict()))
    nxt = a.next_batch(4)
    c = _loader(small)
    c.load_state_dict(state)
    again = c.next_batch(4)
    assert nxt["meta"] == again["meta"] and np.array_equal(nxt["keypoints"], again["keypoints"])
    assert np.array_equal(nxt["K"], again["K"])  # same crop jitter


@functools.lru_cache(maxsize=1)
def _true_body(spacing_mm: float):
    """The truth rig and one jitted render of it: ``(rig, render(params, K, K_full, dist, size))``."""
    import jax

    from distill.body import forward
    from distill.components import truth_rig
    from distill.render import rasterize

    rig = truth_rig(spacing_mm)

    @functools.partial(jax.jit, static_argnames="size")
    def render(params, K, K_full, dist, size):
        r = rasterize(forward(rig, params).vertices, rig.faces, K, size, lens=(K_full, dist))
        return r.depth, r.mask

    return rig, render


def _true_depth(cfg, rec, cam, frame, batch, i):
    """Camera-frame depth, mm, and mask of the true (infant) body rendered into sample ``i``'s crop."""
    from distill.truth import true_params
    from mvbench.lens import pad_dist

    rig, render = _true_body(float(cfg.data.mesh_spacing_mm))
    z, valid = true_params(rig, rec, cam, [frame])
    assert valid[0]
    dist = np.asarray(pad_dist(batch["dist"][i].astype(np.float64)), np.float32)
    depth, mask = render(
        np.asarray(z[0], np.float32), batch["K"][i], batch["K_full"][i], dist, tuple(batch["depth"].shape[1:])
    )
    return np.asarray(depth, np.float64), np.asarray(mask)


def test_synthetic_teacher_keypoints_match_the_true_projection(small):
    """Confident teacher keypoints lie on the true body's projection into the crop (within the
    teacher's noise), and the relative depth is an affine map of the true depth."""
    from distill.truth import true_pose_camera
    from mvbench.skeleton import BodyPose

    cfg, cohort, rig = small
    x = _loader(small).next_batch(4)
    for i, (key, cam, frame) in enumerate(x["meta"]):
        rec = next(r for r in cohort.recordings if r.id == key)
        p = true_pose_camera(rec, cam, [frame])
        kp_cam = BodyPose(
            p["root_R"], p["root_t"], p["joint_rotvec"], p["log_scale"], p["expression"]
        ).keypoints()[0]
        K = x["K"][i].astype(np.float64)
        uv = kp_cam[:, :2] / kp_cam[:, 2:3] @ K[:2, :2].T + K[:2, 2]
        kp = x["keypoints"][i]
        good = kp[:, 2] >= 0.6
        err = np.linalg.norm(kp[good, :2] - uv[good], axis=1)
        assert good.sum() > 50 and np.median(err) < 0.5  # crop px (32 × 24 crop)
        # relative depth = a·z + b of the true body's depth in the crop (the same body rendered
        # through the batch's own crop and lens), NaN off the body
        z_true, mask = _true_depth(cfg, rec, cam, frame, x, i)
        d = x["depth"][i].astype(np.float64)
        both = mask & np.isfinite(d)
        # measured: the same pixels exactly (4 of 4 samples); ≤ 3 of the 768 may differ on an edge
        assert both.sum() > 20 and np.mean(np.isfinite(d) == mask) >= 0.996
        A = np.stack([z_true[both], np.ones(both.sum())], 1)
        (a, b), *_ = np.linalg.lstsq(A, d[both], rcond=None)
        resid = d[both] - A @ (a, b)
        assert 0.5 <= a <= 2.0  # depth_scale_range
        # measured RMS residual 1.1–1.8e-7 of the depth (float32 labels); bound 50× that
        assert np.sqrt(np.mean(resid**2)) < 1e-5 * np.median(np.abs(d[both]))


def test_cached_teacher_round_trip(small, tmp_path):
    from distill import components
    from distill.teachers.cached import CachedTeacher, dump_teacher

    cfg, cohort, rig = small
    teacher = components.make_teacher(cfg)
    rec = next(r for r in cohort.recordings if r.id.startswith("train"))
    bb = rec.load("sapiens", "cam01")
    items = [(rec, "cam01", f) for f in (0, 10, 20)]
    assert (
        dump_teacher(
            teacher, tmp_path, items, (32, 24), lambda r, c, f: bb.bbox[list(bb.frame_index).index(f)]
        )
        == 3
    )
    cached = CachedTeacher(tmp_path)
    for _, cam, f in items:
        a = teacher.label(rec, cam, f, bb.bbox[list(bb.frame_index).index(f)], (32, 24))
        b = cached.label(rec, cam, f, None, (32, 24))
        for k, v in a.arrays().items():
            assert np.array_equal(v, b.arrays()[k], equal_nan=v.dtype.kind == "f"), k
    assert cached.label(rec, "cam01", 30, None, (32, 24)) is None
    from mvbench.errors import InputError

    with pytest.raises(InputError, match="crop_hw"):
        cached.label(rec, "cam01", 0, None, (64, 48))


def test_gate_rejections_are_counted_and_skipped(small):
    from distill import components

    cfg, cohort, rig = small

    class LowScore:
        name, fixed_crop = "low", False

        def __init__(self):
            self.inner = components.make_teacher(cfg)

        def label(self, rec, cam, f, bbox, hw):
            lab = self.inner.label(rec, cam, f, bbox, hw)
            if f % 20 == 0:
                lab.det_score = 0.2
            return lab

    ld = _loader(small, LowScore())
    x = ld.next_batch(6)
    assert all(m[2] % 20 != 0 for m in x["meta"]) and ld.counts["rejected_detection"] >= 1


def test_cached_and_callable_features(small, tmp_path):
    from distill import components
    from distill.features import CachedFeatures, CallableFeatures, write_tokens
    from mvbench.errors import InputError

    cfg, cohort, rig = small
    syn = components.make_features(cfg, rig)
    rec = next(r for r in cohort.recordings if r.id.startswith("train"))
    fi = np.arange(0, 80, 10)
    tok = syn.tokens(rec, "cam01", fi, None)
    assert tok.shape == (8, 32) and np.isfinite(tok).all()
    assert np.isnan(syn.tokens(rec, "cam01", np.array([10_000]), None)).all()  # no truth there
    write_tokens(tmp_path, rec, "cam01", fi, tok)
    cached = CachedFeatures(tmp_path)
    assert cached.token_dim == 32
    back = cached.tokens(rec, "cam01", np.array([10, 15, 70]), None)
    assert np.array_equal(back[[0, 2]], tok[[1, 7]]) and np.isnan(back[1]).all()
    assert np.isnan(cached.tokens(rec, "cam02", fi, None)).all()  # no file: missing
    fn = CallableFeatures(lambda r, c, f, b: np.zeros((len(f), 32)), 32)
    assert fn.tokens(rec, "cam01", fi, np.zeros((8, 4))).shape == (8, 32)
    with pytest.raises(InputError, match="returned"):
        CallableFeatures(lambda r, c, f, b: np.zeros((1, 5)), 32).tokens(rec, "cam01", fi, np.zeros((8, 4)))


def _pattern_features(calls):
    """A callable feature source that 'reads' a crop image (a fixed pattern per frame), applies the
    loader's photometric draw to it, and returns image statistics as the token."""
    from distill.augment import apply_photometric
    from distill.features.callable import CallableFeatures

    def fn(recording, camera, frame_index, bbox, augment):
        calls.append((np.array(bbox), list(augment)))
        out = []
        for f, a in zip(frame_index, augment):
            yy, xx = np.mgrid[0:32, 0:24]
            img = (
                np.stack([(xx + f) % 7 / 7.0, (yy % 5) / 5.0, ((xx + yy) % 3) / 3.0], -1).astype(np.float32)
                * 0.8
                + 0.1
            )
            img = apply_photometric(img, a)
            hf = np.abs(np.diff(img, axis=1)).mean()
            out.append(np.r_[img.mean((0, 1)), img.std(), hf, np.zeros(27)])
        return np.asarray(out, np.float32)

    return CallableFeatures(fn, 32, name="pattern")


def test_augmentation_changes_the_input_not_the_labels(small):
    from distill import components
    from distill.loader import OnlineLoader

    cfg, cohort, _ = small
    calls = []
    loader = OnlineLoader(cfg, cohort, components.make_teacher(cfg), _pattern_features(calls))
    key = loader._train[0].key
    cam, frames = next(iter(loader._train[0].frames.items()))
    frame = int(frames[frames % 10 == 0][0])
    plain, _ = loader.make_sample(key, cam, frame, None, None)
    aug, _ = loader.make_sample(key, cam, frame, None, np.random.default_rng(5))
    assert plain["augment"] is None and aug["augment"] is not None and not aug["augment"].identity
    for k in ("keypoints", "depth", "normals", "segmentation", "mask", "K"):  # labels and crop unchanged
        np.testing.assert_array_equal(plain[k], aug[k])
    assert np.abs(plain["tokens"] - aug["tokens"]).max() > 1e-3  # the input changed
    # crop-scale jitter: the features get the jittered box; labels are made for that crop, so the
    # teacher's keypoints are the same points of the image (noise is drawn in image px per frame)
    from distill.crop import CropCamera

    jit, _ = loader.make_sample(key, cam, frame, np.random.default_rng(1), None)
    assert not np.allclose(calls[-1][0], calls[0][0])
    K_full = loader._info[key].K[cam]
    full = []
    for s, box in ((plain, calls[0][0][0]), (jit, calls[-1][0][0])):
        crop = CropCamera.from_bbox(box, K_full, size=tuple(cfg.data.crop_hw))
        full.append(crop.to_full(s["keypoints"][:, :2]))
    ok = (plain["keypoints"][:, 2] > 0.6) & (jit["keypoints"][:, 2] > 0.6)
    assert ok.sum() > 30
    assert np.median(np.linalg.norm(full[0][ok] - full[1][ok], axis=-1)) < 0.5


def test_photometric_draws_act_as_configured():
    from distill.augment import Photometric, apply_photometric, sample_photometric

    rng = np.random.default_rng(0)
    img = rng.uniform(0.2, 0.8, (40, 30, 3)).astype(np.float32)
    assert apply_photometric(img, Photometric()) is img and apply_photometric(img, None) is img
    brighter = apply_photometric(img, Photometric(brightness=0.1))
    np.testing.assert_allclose(brighter, img + 0.1, atol=1e-6)
    flat = apply_photometric(img, Photometric(contrast=0.5))
    assert flat.std() == pytest.approx(0.5 * img.std(), rel=1e-4)
    np.testing.assert_allclose(flat.mean((0, 1)), img.mean((0, 1)), atol=1e-6)
    red = apply_photometric(img, Photometric(colour=(1.2, 1.0, 1.0)))
    np.testing.assert_allclose(red[..., 0], np.clip(img[..., 0] * 1.2, 0, 1), atol=1e-6)
    np.testing.assert_allclose(red[..., 1:], img[..., 1:], atol=1e-6)
    blurred = apply_photometric(img, Photometric(blur_px=1.5))
    assert np.abs(np.diff(blurred, axis=0)).mean() < 0.5 * np.abs(np.diff(img, axis=0)).mean()
    u8 = (img * 255).astype(np.uint8)
    out = apply_photometric(u8, Photometric(brightness=0.05))
    assert out.dtype == np.uint8 and int(out.astype(int).mean() - u8.astype(int).mean()) in (12, 13)
    draws = [sample_photometric(rng, 0.1, 0.2, 0.1, 1.0) for _ in range(200)]
    assert max(abs(d.brightness) for d in draws) <= 0.1 and all(
        np.exp(-0.2) <= d.contrast <= np.exp(0.2) for d in draws
    )
    assert all(0 <= d.blur_px <= 1.0 for d in draws) and len({d.colour for d in draws}) == 200
    assert sample_photometric(rng, 0, 0, 0, 0).identity
