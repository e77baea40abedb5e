"""The SAM 3D Body feature plug-in (distill.features.sam3dbody) with a test-built runner in place
of the real model (which cannot be downloaded here): frames read from the video, the bbox and
intrinsics handed to the model, the cache written in the cached-feature schema and read back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest


class MeanColourRunner:
    """A small stand-in model: token = mean colour of the bbox region and its box; base = zeros."""

    token_dim = 8

    def __init__(self):
        self.calls = []

    def run(self, image_rgb, boxes, K):
        self.calls.append((np.asarray(boxes).copy(), np.asarray(K).copy(), image_rgb.shape))
        x0, y0, x1, y1 = np.round(boxes[0]).astype(int)
        patch = image_rgb[max(y0, 0) : y1, max(x0, 0) : x1].reshape(-1, 3).astype(np.float32)
        tok = np.concatenate([patch.mean(0) / 255.0, boxes[0] / 100.0, [1.0]])[None]
        return tok, np.zeros((1, 522), np.float32)


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("feat_cohort")
    write_cohort(
        path,
        SynthConfig(subjects=1, train_subjects=0, frames=12, cameras=2, recordings_per_session=1, seed=2),
        overwrite=True,
    )
    return path


def _write_video(rec, cam, n, size):
    """Frame f: the left half red with intensity 10·f, the right half green (BGR video)."""
    W, H = size
    path = rec.video_path(cam)
    path.parent.mkdir(parents=True, exist_ok=True)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (W, H))
    for f in range(n):
        img = np.zeros((H, W, 3), np.uint8)
        img[:, : W // 2, 2] = 10 * f
        img[:, W // 2 :, 1] = 200
        vw.write(img)
    vw.release()


def test_plugin_reads_crops_and_writes_the_cache(cohort, tmp_path):
    from distill.features.cached import CachedFeatures
    from distill.features.sam3dbody import SAM3DBodyFeatures
    from mvbench.cohort import load_cohort

    rec = load_cohort(cohort).subjects[0].recordings[0]
    cam = rec.session.rig().names[0]
    _write_video(rec, cam, 12, (160, 120))
    runner = MeanColourRunner()
    feats = SAM3DBodyFeatures(runner, cache=tmp_path / "tokens")
    fi = np.array([2, 5, 9, 30])  # 30 is past the video's end
    bbox = np.array([[0, 0, 40, 60], [0, 0, 40, 60], [100, 10, 150, 90], [0, 0, 40, 60]], float)
    bbox_nan = bbox.copy()
    tok = feats.tokens(rec, cam, fi, bbox)
    assert tok.shape == (4, 8) and np.all(np.isnan(tok[3]))
    # red channel of the left crop = 10·f / 255 (mp4 compression: ±3 levels), green on the right crop
    np.testing.assert_allclose(tok[:2, 0], [20 / 255, 50 / 255], atol=4 / 255)
    assert tok[2, 1] > 0.7 and tok[2, 0] < 0.05
    np.testing.assert_allclose(runner.calls[0][1], np.asarray(rec.session.rig()[cam].K), rtol=1e-6)
    # the cache: CachedFeatures reads the tokens back; bbox, base and K are recorded
    back = CachedFeatures(tmp_path / "tokens", 8).tokens(rec, cam, fi)
    np.testing.assert_array_equal(back[:3], tok[:3])
    assert np.all(np.isnan(back[3]))
    from distill.features.cached import token_path

    with np.load(token_path(tmp_path / "tokens", rec, cam)) as z:
        assert z["frame_index"].tolist() == [2, 5, 9]
        np.testing.assert_array_equal(z["bbox"], bbox[:3].astype(np.float32))
        assert z["base_params"].shape == (3, 522) and z["cam_K"].shape == (3, 3)
    # a second call merges (frame 5 again with another box replaces the old row)
    bbox_nan[1] = [100, 10, 150, 90]
    feats.tokens(rec, cam, np.array([5, 11]), bbox_nan[[1, 2]])
    with np.load(token_path(tmp_path / "tokens", rec, cam)) as z:
        assert z["frame_index"].tolist() == [2, 5, 9, 11]
        np.testing.assert_array_equal(z["bbox"][1], np.float32([100, 10, 150, 90]))


def test_nan_bbox_and_missing_video(cohort, tmp_path):
    from distill.features.sam3dbody import SAM3DBodyFeatures
    from mvbench.cohort import load_cohort
    from mvbench.errors import InputError

    rec = load_cohort(cohort).subjects[0].recordings[0]
    cam = rec.session.rig().names[1]  # no video written for this camera
    feats = SAM3DBodyFeatures(MeanColourRunner())
    assert np.all(np.isnan(feats.tokens(rec, cam, np.array([0]), np.full((1, 4), np.nan))))
    with pytest.raises(InputError, match="video"):
        feats.tokens(rec, cam, np.array([0]), np.array([[0, 0, 10, 10.0]]))


def test_real_runner_needs_the_package(tmp_path):
    from distill.features.sam3dbody import factory
    from mvbench.errors import InputError

    with pytest.raises(InputError, match="SAM 3D Body is not installed"):
        factory(checkpoint=str(tmp_path / "model.ckpt"))
