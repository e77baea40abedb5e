"""The top-down model pipeline (mvbench.models): decoders, crops, normalisation, and the whole chain
— video decoding, box, crop, normalisation, batching, ONNX inference, decoding, inverse affine — on
test-built ONNX graphs whose keypoints are known functions of the image (peaks at bright spots)."""

import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.models.affine import apply_affine, invert_affine, padded_boxes, warp_matrices
from mvbench.models.config import PRESETS, parse_pose_spec
from mvbench.models.decoders import decode_heatmap, decode_simcc
from mvbench.models.source import load_pose_source
from mvbench.models.topdown import normalise

import models_util as tm
from models_util import IMAGENET


def _gaussian_heatmaps(centres, shape, sigma=2.0):
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    c = np.asarray(centres, float)
    return np.exp(-0.5 * ((xs - c[..., 0, None, None]) ** 2 + (ys - c[..., 1, None, None]) ** 2) / sigma**2)


def test_dark_and_quadratic_recover_a_subpixel_gaussian_peak():
    rng = np.random.default_rng(0)
    centres = rng.uniform(5, 40, size=(4, 3, 2))
    hm = _gaussian_heatmaps(centres, (64, 48))
    xy, conf = decode_heatmap(hm, "dark", blur_sigma=1.0)
    assert np.abs(xy - centres).max() < 0.02  # DARK is exact for a Gaussian up to the blur's edge effects
    xq, _ = decode_heatmap(hm, "quadratic")
    assert np.abs(xq - centres).max() < 0.2
    xn, _ = decode_heatmap(hm, "none")
    assert np.abs(xn - centres).max() <= np.sqrt(0.5) + 1e-9
    assert np.abs(xq - centres).mean() < np.abs(xn - centres).mean()
    assert np.allclose(conf, hm.reshape(4, 3, -1).max(-1))


def test_decoders_give_nan_and_zero_confidence_for_nan_outputs():
    hm = _gaussian_heatmaps(np.full((2, 2, 2), 10.0), (32, 24))
    hm[1, 0] = np.nan
    xy, conf = decode_heatmap(hm)
    assert np.isnan(xy[1, 0]).all() and conf[1, 0] == 0 and np.isfinite(xy[0]).all()
    sx, sy = np.zeros((1, 2, 20)), np.zeros((1, 2, 30))
    sx[0, :, 7], sy[0, :, 11] = 3.0, 0.6
    sx[0, 1, 0] = np.nan
    xy, conf = decode_simcc(sx, sy)
    assert np.allclose(xy[0, 0], [7, 11]) and conf[0, 0] == pytest.approx(0.6)  # min of maxima, clipped
    assert np.isnan(xy[0, 1]).all() and conf[0, 1] == 0


def test_padded_boxes_keep_centre_and_aspect_and_warp_round_trips():
    bbox = np.array([[10, 20, 110, 60], [0, 0, 30, 200.0]])
    centre, size = padded_boxes(bbox, 1.25, 0.75)
    assert np.allclose(centre, [[60, 40], [15, 100]])
    assert np.allclose(size[:, 0] / size[:, 1], 0.75)
    assert np.allclose(size, [[125, 125 / 0.75], [250 * 0.75, 250]])
    pts = np.random.default_rng(1).uniform(0, 200, (2, 5, 2))
    for coords in ("centre", "mmpose", "udp"):
        M = warp_matrices(centre, size, (192, 256), coords)
        assert np.allclose(apply_affine(invert_affine(M), apply_affine(M, pts)), pts)
    # the centre convention maps the box's left edge to the crop's left edge (−½ px)
    M = warp_matrices(centre, size, (192, 256), "centre")
    left = centre[:, 0] - size[:, 0] / 2
    assert np.allclose(apply_affine(M, np.stack([left, centre[:, 1]], -1)[:, None])[:, 0, 0], -0.5)


def test_normalise_matches_hand_computation():
    crops = np.random.default_rng(2).integers(0, 256, (2, 4, 3, 3), dtype=np.uint8)
    x = normalise(crops, (10, 20, 30), (2, 4, 8), rgb=True)
    assert x.shape == (2, 3, 4, 3) and x.dtype == np.float32
    assert np.allclose(x[:, 0], (crops[..., 2] - 10.0) / 2)  # channel 0 is R = BGR's last
    assert np.allclose(x[:, 2], (crops[..., 0] - 30.0) / 8)


@pytest.mark.parametrize("decoder", ["heatmap", "simcc"])
@pytest.mark.parametrize("input_wh", [(192, 256), (288, 384)])
@pytest.mark.parametrize("coords", ["centre", "mmpose"])
def test_chain_recovers_bright_targets_within_one_pixel(tmp_path, decoder, input_wh, coords):
    video, red, blue, box = tm.spot_video(tmp_path)
    # keypoints 0–8 follow input channel 0 (R after the rgb flag), 9–16 channel 2 (B)
    path = tm.peak_model(
        tmp_path / "m.onnx", 17, input_wh, decoder, coords=coords, channels=[0] * 9 + [2] * 8
    )
    model = load_pose_source(
        f"onnx:{path}:layout=coco17:decoder={decoder}:coords={coords}:batch=3:{IMAGENET}"
    )
    kp = tm.run_in_boxes(model, video, box)
    assert kp.keypoints.shape == (7, 17, 3) and np.array_equal(kp.frame_index, np.arange(7))
    err_red = np.linalg.norm(kp.keypoints[:, :9, :2] - red[:, None], axis=-1)
    err_blue = np.linalg.norm(kp.keypoints[:, 9:, :2] - blue[:, None], axis=-1)
    assert err_red.max() <= 1.0 and err_blue.max() <= 1.0
    assert (kp.keypoints[..., 2] > 0.2).all() and (kp.keypoints[..., 2] <= 1).all()
    assert np.allclose(kp.bbox, box)


def test_chain_fails_when_the_pixel_convention_or_channel_order_is_wrong(tmp_path):
    """The ≤ 1 px test has teeth: a half-pixel convention mismatch or BGR/RGB swap is caught."""
    video, red, blue, box = tm.spot_video(tmp_path, T=3)
    path = tm.peak_model(
        tmp_path / "m.onnx", 17, (192, 256), "heatmap", coords="mmpose", channels=[0] * 9 + [2] * 8
    )
    wrong_coords = load_pose_source(f"onnx:{path}:layout=coco17:coords=centre:{IMAGENET}")
    err = np.linalg.norm(
        tm.run_in_boxes(wrong_coords, video, box).keypoints[:, :9, :2] - red[:, None], axis=-1
    )
    assert err.min() > 2.0
    swapped = load_pose_source(
        f"onnx:{path}:layout=coco17:coords=mmpose:bgr:mean=123.675,116.28,103.53:std=58.395,57.12,57.375"
    )
    kp = tm.run_in_boxes(swapped, video, box).keypoints
    assert np.linalg.norm(kp[:, :9, :2] - blue[:, None], axis=-1).max() <= 1.0  # channel 0 is now B


def test_preset_and_fixed_batch_graph(tmp_path):
    """rtmpose-256x192 (mmpose SimCC, ImageNet RGB) on a graph with a fixed batch of 4 fed 7 frames."""
    video, red, _, box = tm.spot_video(tmp_path)
    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "simcc", coords="mmpose", fixed_batch=4)
    model = load_pose_source(f"onnx:{path}:preset=rtmpose-256x192:batch=5")
    assert model.config.input_wh == (192, 256) and model.config.rgb
    kp = tm.run_in_boxes(model, video, box)
    assert np.linalg.norm(kp.keypoints[..., :2] - red[:, None], axis=-1).max() <= 1.0


def test_vitpose_preset_udp(tmp_path):
    """vitpose-256x192: UDP warp and UDP heatmap grid, DARK refinement."""
    video, red, blue, box = tm.spot_video(tmp_path, T=3)
    path = tm.peak_model(
        tmp_path / "m.onnx", 17, (192, 256), "heatmap", coords="udp", channels=[0] * 9 + [2] * 8
    )
    kp = tm.run_in_boxes(load_pose_source(f"onnx:{path}:preset=vitpose-256x192"), video, box).keypoints
    assert np.linalg.norm(kp[:, :9, :2] - red[:, None], axis=-1).max() <= 1.0
    assert np.linalg.norm(kp[:, 9:, :2] - blue[:, None], axis=-1).max() <= 1.0


def test_sapiens_preset_at_full_size(tmp_path):
    """sapiens-1024x768: 308 keypoints, 768x1024 input, 192x256 UDP heatmaps."""
    video, red, _, box = tm.spot_video(tmp_path, T=2)
    path = tm.peak_model(tmp_path / "m.onnx", 308, (768, 1024), "heatmap", coords="udp", sigma_px=6.0)
    kp = tm.run_in_boxes(load_pose_source(f"onnx:{path}:preset=sapiens-1024x768:batch=1"), video, box)
    assert kp.layout == "goliath308" and kp.keypoints.shape == (2, 308, 3)
    assert np.linalg.norm(kp.keypoints[..., :2] - red[:, None], axis=-1).max() <= 1.0


def test_wholebody_preset(tmp_path):
    """rtmw-384x288: COCO-WholeBody-133 SimCC at 288x384."""
    video, red, _, box = tm.spot_video(tmp_path, T=2)
    path = tm.peak_model(tmp_path / "m.onnx", 133, (288, 384), "simcc", coords="mmpose")
    kp = tm.run_in_boxes(load_pose_source(f"onnx:{path}:preset=rtmw-384x288"), video, box)
    assert kp.layout == "coco_wholebody133" and kp.keypoints.shape == (2, 133, 3)
    assert np.linalg.norm(kp.keypoints[..., :2] - red[:, None], axis=-1).max() <= 1.0


def test_frames_without_a_box_give_missing_keypoints(tmp_path):
    video, red, _, box = tm.spot_video(tmp_path, T=4)
    box = box.copy()
    box[[1, 3]] = np.nan
    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap")
    kp = tm.run_in_boxes(load_pose_source(f"onnx:{path}:layout=coco17:{IMAGENET}"), video, box).keypoints
    assert np.isnan(kp[[1, 3], :, :2]).all() and (kp[[1, 3], :, 2] == 0).all()
    assert np.linalg.norm(kp[[0, 2], :, :2] - red[[0, 2], None], axis=-1).max() <= 1.0


def test_unknown_layout_fails_at_first_use(tmp_path):
    video, _, _, box = tm.spot_video(tmp_path, T=2)
    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap")
    model = load_pose_source(f"onnx:{path}:layout=lab_layout")  # may come from COHORT/layouts/ later
    with pytest.raises(InputError, match="unknown layout 'lab_layout'"):
        tm.run_in_boxes(model, video, box)


def test_output_not_matching_layout_is_one_clear_error(tmp_path):
    video, _, _, box = tm.spot_video(tmp_path, T=2)
    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap")
    model = load_pose_source(f"onnx:{path}:layout=goliath308")
    with pytest.raises(InputError, match=r"17 keypoints, but layout goliath308 has 308") as e:
        tm.run_in_boxes(model, video, box)
    assert e.value.path == str(path)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("onnx:{p}:layout=coco17:input=abc", "bad value 'abc' for input_wh"),
        ("onnx:{p}:layout=coco17:decoder=argmax", "decoder must be one of heatmap, simcc"),
        ("onnx:{p}:preset=nope", "unknown preset 'nope'"),
        ("onnx:{p}:colour=red", "unknown option 'colour'"),
        ("onnx:{p}", "needs layout=NAME or preset=NAME"),
        ("onnx:{p}:layout=coco17:input=100x100", "input=100x100 but the model takes 192x256"),
        ("onnx:{missing}:layout=coco17", "ONNX model not found"),
        ("onnx:{bad}:layout=coco17", "not a loadable ONNX model"),
    ],
)
def test_bad_specs_are_one_line_errors(tmp_path, spec, message):
    p = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap", fixed_batch=1)
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    text = spec.format(p=p, missing=tmp_path / "none.onnx", bad=tmp_path / "bad.onnx")
    with pytest.raises(InputError, match=message):
        load_pose_source(text)


def test_presets_document_their_source_and_parse():
    for name, preset in PRESETS.items():
        _, _, cfg = parse_pose_spec(f"onnx:x.onnx:preset={name}")
        assert cfg.input_wh and preset.source
        assert name.startswith("sapiens-dense") or (cfg.layout and cfg.decoder)
    _, _, cfg = parse_pose_spec("onnx:x.onnx:preset=sapiens-1024x768:batch=2")
    assert cfg.input_wh == (768, 1024) and cfg.layout == "goliath308" and cfg.coords == "udp"
    assert cfg.mean == (123.675, 116.28, 103.53) and cfg.std == (58.395, 57.12, 57.375) and cfg.batch == 2


def test_threaded_pipeline_equals_in_order_inference_bit_for_bit(tmp_path):
    """Decode-ahead, prepare and inference threads; batches cut across frames (frames without a box
    are not run): the same keypoints as `infer` on all frames at once, with or without padding the
    last batch to the batch size."""
    import cv2

    video, red, _, box = tm.spot_video(tmp_path, T=7)
    box = box.copy()
    box[[2, 5]] = np.nan
    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap")
    model = load_pose_source(f"onnx:{path}:layout=coco17:batch=3:{IMAGENET}")
    cap = cv2.VideoCapture(str(video))
    frames = [cap.read()[1] for _ in range(7)]
    cap.release()
    expect = model.infer(frames, box)
    assert np.isnan(expect[[2, 5], :, :2]).all() and (expect[[2, 5], :, 2] == 0).all()
    got = tm.run_in_boxes(model, video, box)
    assert got.keypoints.tobytes() == expect.tobytes() and np.array_equal(
        got.bbox, box.astype(np.float32), equal_nan=True
    )
    padded = load_pose_source(f"onnx:{path}:layout=coco17:batch=3:pad=1:{IMAGENET}")
    sizes = []
    runner = padded.runner
    padded.runner = lambda x: sizes.append(len(x)) or runner(x)  # records the batch shapes it is given
    assert tm.run_in_boxes(padded, video, box).keypoints.tobytes() == expect.tobytes()
    assert sizes == [3, 3]  # 5 boxes: 3 + 2, the last padded to 3
    pyav = load_pose_source(f"onnx:{path}:layout=coco17:batch=3:video=pyav:video_threads=1:{IMAGENET}")
    assert (
        tm.run_in_boxes(pyav, video, box).keypoints.tobytes() == expect.tobytes()
    )  # the same pixels from PyAV


def test_several_boxes_per_frame_give_the_several_people_form(tmp_path):
    video, red, blue, box = tm.spot_video(tmp_path, T=5)
    other = box + [60, 90, 60, 90]
    two = np.stack([box, other], axis=1)  # [T, 2, 4]
    two[3, 1] = np.nan  # frame 3: one person only
    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap", channels=[0] * 9 + [2] * 8)
    model = load_pose_source(f"onnx:{path}:layout=coco17:batch=4:{IMAGENET}")
    kp = model.run_video(video, lambda f, images=None: two[f])
    assert kp.multi and kp.keypoints.shape == (5, 2, 17, 3) and kp.bbox.shape == (5, 2, 4)
    first = tm.run_in_boxes(model, video, box).keypoints
    second = tm.run_in_boxes(model, video, np.where(np.isnan(two[:, 1]), np.nan, other)).keypoints
    assert (
        kp.keypoints[:, 0].tobytes() == first.tobytes() and kp.keypoints[:, 1].tobytes() == second.tobytes()
    )
    assert np.isnan(kp.keypoints[3, 1, :, :2]).all() and (kp.keypoints[3, 1, :, 2] == 0).all()
    from mvbench.keypoints import validate

    validate(kp, "several people")


def test_device_choice_and_what_runs_is_reported(tmp_path):
    from mvbench.models.device import onnx_providers, parse_device, worker_gpus

    path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap")
    cpu = load_pose_source(f"onnx:{path}:layout=coco17", device=parse_device("cpu"))
    assert cpu.device_used == "onnxruntime CPUExecutionProvider"
    assert load_pose_source(f"onnx:{path}:layout=coco17", device=parse_device("auto")).device_used.startswith(
        "onnxruntime"
    )
    with pytest.raises(
        InputError, match="provider cuda: onnxruntime has only"
    ):  # never a silent CPU fall-back
        load_pose_source(f"onnx:{path}:layout=coco17", device=parse_device("cuda:1"))
    gpu = ["CUDAExecutionProvider", "TensorrtExecutionProvider", "CPUExecutionProvider"]
    assert onnx_providers("cuda", gpu, 1) == [
        ("CUDAExecutionProvider", {"device_id": 1}),
        "CPUExecutionProvider",
    ]
    assert onnx_providers("tensorrt", gpu, 0)[0] == ("TensorrtExecutionProvider", {"device_id": 0})
    assert onnx_providers("auto", ["CPUExecutionProvider"]) == ["CPUExecutionProvider"]
    with pytest.raises(InputError, match="--device must be cpu, cuda, cuda:N or auto"):
        parse_device("gpu0")
    assert worker_gpus(2, 1, ["5", "7"]) == ["5", "7"] and worker_gpus(1, 2, ["0", "1", "2"]) == ["0,1"]
    with pytest.raises(InputError, match="needs 4 GPU"):
        worker_gpus(2, 2, ["0", "1"])
