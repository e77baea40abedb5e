"""Small ONNX graphs whose outputs are known functions of the input, and videos with known bright
targets: what the tests and ``benchmarks/predict.py`` run the pipeline on (no weights can be
downloaded here). Built with the ``onnx`` package (the ``test`` extra).

:func:`peak_model`: keypoint ``j`` is where input channel ``channels[j]`` is brightest. The graph
computes ``relu(x[:, c_j])`` and samples its Gaussian-smoothed copy at the output grid's input
positions — ``(i + ½)·s − ½`` (``centre``), ``i·s`` (``mmpose``) or ``i·(W − 1)/(w − 1)`` (``udp``),
written out here independently of :mod:`mvbench.models.decoders` — as heatmaps ``[N, J, h, w]``
or as SimCC pairs ``[N, J, W·r]``, ``[N, J, H·r]`` (separable: two MatMuls per axis). A Gaussian
spot in the image therefore gives a peak exactly at its (crop-space) centre.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float, UInt8

OPSET = 17
IMAGENET = (
    "rgb:mean=123.675,116.28,103.53:std=58.395,57.12,57.375"  # the spec options of ImageNet normalisation
)
RED, BLUE = (0, 0, 255), (255, 0, 0)  # BGR


def grid_positions(n_out: int, n_in: int, coords: str) -> np.ndarray:
    """``[n_out]``: the input position of each output-grid cell under ``coords`` (module docstring)."""
    i = np.arange(n_out, dtype=np.float64)
    s = n_in / n_out
    if coords == "centre":
        return (i + 0.5) * s - 0.5
    if coords == "mmpose":
        return i * s
    if coords == "udp":
        return i * (n_in - 1) / (n_out - 1)
    raise ValueError(coords)


def smoothing(n_in: int, positions: np.ndarray, sigma: float) -> np.ndarray:
    """``[n_in, n_out]``: column k is a Gaussian over input pixels centred at ``positions[k]``."""
    u = np.arange(n_in, dtype=np.float64)[:, None]
    g = np.exp(-0.5 * ((u - positions[None, :]) / sigma) ** 2)
    return (g / (np.sqrt(2 * np.pi) * sigma)).astype(np.float32)


def _save(graph, path) -> Path:
    import onnx
    from onnx import helper

    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="mvbench-tests"
    )
    model.ir_version = 8
    onnx.checker.check_model(model)
    path = Path(path)
    onnx.save(model, str(path))
    return path


def peak_model(
    path: str | Path,
    n_joints: int,
    input_wh: tuple[int, int],
    output: str = "heatmap",
    *,
    stride: int = 4,
    split: float = 2.0,
    coords: str = "centre",
    sigma_px: float = 2.0,
    channels: Sequence[int] | None = None,
    gain: float = 0.4,
    fixed_batch: int | None = None,
) -> Path:
    """Write the peak model (module docstring) to ``path``.

    Args:
        n_joints: J; input_wh: (W, H) of the input.
        output: ``heatmap`` (grid ``W/stride × H/stride``) or ``simcc`` (``W·split``, ``H·split`` bins).
        coords: which output-grid convention the graph is built for.
        sigma_px: smoothing (input px). channels: ``[J]`` input channel per keypoint (default 0).
        gain: output scale (heatmap peaks ~0.3–0.9 for a 255 spot under ImageNet normalisation).
        fixed_batch: a fixed batch dimension (default dynamic).
    """
    from onnx import TensorProto, helper, numpy_helper

    W, H = input_wh
    ch = np.zeros(n_joints, int) if channels is None else np.asarray(channels, int)
    # computed once per distinct input channel, then gathered out to the J keypoints (cheap at 308)
    distinct, which = np.unique(ch, return_inverse=True)
    sel = np.zeros((len(distinct), 3, 1, 1), np.float32)
    sel[np.arange(len(distinct)), distinct] = 1.0
    if output == "heatmap":
        w_out, h_out = W // stride, H // stride
    else:
        w_out, h_out = int(round(W * split)), int(round(H * split))
    gx = smoothing(W, grid_positions(w_out, W, coords), sigma_px)  # [W, w]
    gy = smoothing(H, grid_positions(h_out, H, coords), sigma_px)  # [H, h]
    inits = [
        numpy_helper.from_array(sel, "sel"),
        numpy_helper.from_array(gx, "gx"),
        numpy_helper.from_array(np.ascontiguousarray(gy.T), "gyT"),
        numpy_helper.from_array(np.array(gain, np.float32), "gain"),
        numpy_helper.from_array(which.astype(np.int64), "which"),
    ]
    nodes = [helper.make_node("Conv", ["x", "sel"], ["c"]), helper.make_node("Relu", ["c"], ["r"])]
    batch = fixed_batch if fixed_batch else "N"
    if output == "heatmap":
        nodes += [
            helper.make_node("MatMul", ["r", "gx"], ["rx"]),  # [N, J, H, w]
            helper.make_node("MatMul", ["gyT", "rx"], ["hm0"]),  # [N, J, h, w]
            helper.make_node("Mul", ["hm0", "gain"], ["hm1"]),
            helper.make_node("Gather", ["hm1", "which"], ["heatmaps"], axis=1),
        ]
        outputs = [
            helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, [batch, n_joints, h_out, w_out])
        ]
    elif output == "simcc":
        # smooth along the other axis too, so the 1-D profiles peak at the spot's centre
        gyy = smoothing(H, np.arange(H, dtype=np.float64), sigma_px)
        gxx = smoothing(W, np.arange(W, dtype=np.float64), sigma_px)
        inits += [
            numpy_helper.from_array(np.ascontiguousarray(gyy.T), "gyyT"),
            numpy_helper.from_array(gxx, "gxx"),
        ]
        nodes += [
            helper.make_node("MatMul", ["gyyT", "r"], ["ry"]),
            helper.make_node("MatMul", ["ry", "gxx"], ["s"]),
            # profile along x: the row through the brightest point ≈ max over rows
            helper.make_node("ReduceMax", ["s"], ["px"], axes=[2], keepdims=0),  # [N, J, W]
            helper.make_node("ReduceMax", ["s"], ["py"], axes=[3], keepdims=0),  # [N, J, H]
            helper.make_node("MatMul", ["px", "gx"], ["sx0"]),
            helper.make_node("MatMul", ["py", "gyTT"], ["sy0"]),
            helper.make_node("Mul", ["sx0", "gain"], ["sx1"]),
            helper.make_node("Mul", ["sy0", "gain"], ["sy1"]),
            helper.make_node("Gather", ["sx1", "which"], ["simcc_x"], axis=1),
            helper.make_node("Gather", ["sy1", "which"], ["simcc_y"], axis=1),
        ]
        inits.append(numpy_helper.from_array(gy, "gyTT"))
        outputs = [
            helper.make_tensor_value_info("simcc_x", TensorProto.FLOAT, [batch, n_joints, w_out]),
            helper.make_tensor_value_info("simcc_y", TensorProto.FLOAT, [batch, n_joints, h_out]),
        ]
    else:
        raise ValueError(output)
    graph = helper.make_graph(
        nodes,
        "peak",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [batch, 3, H, W])],
        outputs,
        inits,
    )
    return _save(graph, path)


def trivial_model(path: str | Path, n_joints: int, input_wh: tuple[int, int], stride: int = 4) -> Path:
    """A near-free heatmap model (average-pool of channel 0, repeated per keypoint): the toolkit's overhead."""
    from onnx import TensorProto, helper, numpy_helper

    W, H = input_wh
    sel = np.zeros((n_joints, 3, 1, 1), np.float32)
    sel[:, 0] = 1.0 / 255
    nodes = [
        helper.make_node(
            "AveragePool", ["x"], ["p"], kernel_shape=[stride, stride], strides=[stride, stride]
        ),
        helper.make_node("Conv", ["p", "sel"], ["heatmaps"]),
    ]
    graph = helper.make_graph(
        nodes,
        "trivial",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, H, W])],
        [
            helper.make_tensor_value_info(
                "heatmaps", TensorProto.FLOAT, ["N", n_joints, H // stride, W // stride]
            )
        ],
        [numpy_helper.from_array(sel, "sel")],
    )
    return _save(graph, path)


def conv_model(
    path: str | Path,
    n_joints: int,
    input_wh: tuple[int, int],
    width: int = 128,
    depth: int = 2,
    seed: int = 0,
) -> Path:
    """A realistically sized heatmap network with random weights (stride-4 stem, ``depth`` 3×3 convs of
    ``width`` channels at 1/4 resolution: ~1.9 GFLOP per 256×192 crop at the defaults, about RTMPose-m's)."""
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    W, H = input_wh
    inits, nodes, prev, cin = [], [], "x", 3
    layers = [(32, 3, 2), (width // 2, 3, 2)] + [(width, 3, 1)] * depth
    for k, (cout, ks, st) in enumerate(layers):
        w = (rng.standard_normal((cout, cin, ks, ks)) * np.sqrt(2.0 / (cin * ks * ks))).astype(np.float32)
        inits += [
            numpy_helper.from_array(w, f"w{k}"),
            numpy_helper.from_array(np.zeros(cout, np.float32), f"b{k}"),
        ]
        nodes += [
            helper.make_node(
                "Conv", [prev, f"w{k}", f"b{k}"], [f"c{k}"], strides=[st, st], pads=[1, 1, 1, 1]
            ),
            helper.make_node("Relu", [f"c{k}"], [f"r{k}"]),
        ]
        prev, cin = f"r{k}", cout
    head = (rng.standard_normal((n_joints, cin, 1, 1)) * 0.01).astype(np.float32)
    inits.append(numpy_helper.from_array(head, "head"))
    nodes += [
        helper.make_node("Conv", [prev, "head"], ["h"]),
        helper.make_node("Sigmoid", ["h"], ["heatmaps"]),
    ]
    graph = helper.make_graph(
        nodes,
        "conv",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, H, W])],
        [helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, ["N", n_joints, H // 4, W // 4])],
        inits,
    )
    return _save(graph, path)


def constant_detector(
    path: str | Path, candidates: Float[np.ndarray, "anchors box"], input_wh: tuple[int, int] = (640, 640)
) -> Path:
    """A YOLOv8-layout detector whose output ``[1, 4 + classes, A]`` is the constant ``candidates``
    (``[A, 4 + classes]``: cx, cy, w, h in letterboxed input px, then class scores), whatever the image."""
    from onnx import TensorProto, helper, numpy_helper

    W, H = input_wh
    c = np.asarray(candidates, np.float32).T[None]  # [1, 4 + nc, A]
    inits = [
        numpy_helper.from_array(c, "cand"),
        numpy_helper.from_array(np.zeros((1, 1, 1), np.float32), "zero"),
    ]
    # depend on the input so the graph is a function of it (x·0 + candidates)
    nodes = [
        helper.make_node("ReduceMean", ["x"], ["m"], keepdims=0, axes=[1, 2, 3]),
        helper.make_node("Unsqueeze", ["m", "ax"], ["m3"]),
        helper.make_node("Mul", ["m3", "zero"], ["z"]),
        helper.make_node("Add", ["z", "cand"], ["output0"]),
    ]
    inits.append(numpy_helper.from_array(np.array([1, 2], np.int64), "ax"))
    graph = helper.make_graph(
        nodes,
        "detector",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, H, W])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, c.shape[1], c.shape[2]])],
        inits,
    )
    return _save(graph, path)


def spot_frames(
    centres: Float[np.ndarray, "frames spots 2"],
    colours: Sequence[Sequence[int]],
    size_wh: tuple[int, int],
    sigma_px: float = 5.0,
    background: int = 20,
) -> UInt8[np.ndarray, "frames h w 3"]:
    """``[T, H, W, 3]`` uint8 BGR frames with Gaussian spots: ``centres [T, K, 2]`` px, ``colours [K]`` BGR."""
    W, H = size_wh
    c = np.asarray(centres, np.float64)
    xs, ys = np.arange(W)[None, None, None, :], np.arange(H)[None, None, :, None]
    g = np.exp(-0.5 * (((xs - c[..., 0, None, None]) ** 2 + (ys - c[..., 1, None, None]) ** 2) / sigma_px**2))
    col = np.asarray(colours, np.float64)  # [K, 3]
    img = background + np.einsum("tkhw,kc->thwc", g, col - background)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def write_video(path: str | Path, frames: UInt8[np.ndarray, "frames h w 3"], fps: float = 30.0) -> Path:
    """Write ``[T, H, W, 3]`` BGR frames as an mp4v ``.mp4`` (:func:`mvbench.video.write_video`)."""
    from mvbench.video import write_video as write

    write(path, frames, fps, codec="mp4v")
    return Path(path)


def spot_video(tmp_path: Path, T: int = 7, size: tuple[int, int] = (640, 480)):
    """A video with a red and a blue Gaussian spot at known sub-pixel positions, and person boxes:
    ``(video path, red [T, 2] px, blue [T, 2] px, box [T, 4] x0 y0 x1 y1 px)``."""
    rng = np.random.default_rng(3)
    red = np.stack([200 + 9 * np.arange(T), 150 + 4 * np.arange(T)], -1) + rng.uniform(0, 1, (T, 2))
    blue = red + [90, 130]
    frames = spot_frames(np.stack([red, blue], 1), [RED, BLUE], size, sigma_px=6)
    video = write_video(tmp_path / "spots.mp4", frames)
    box = np.concatenate([red - [60, 50], red + [170, 230]], -1)
    return video, red, blue, box


def run_in_boxes(model, video, box):
    """``model.run_video`` of ``video`` with the person box ``box[f]`` in every frame ``f``."""
    return model.run_video(video, lambda f, images=None: box[f], None)


def dense_model(
    path: str | Path,
    input_wh: tuple[int, int],
    task: str,
    *,
    stride: int = 2,
    classes: int = 5,
    seg_class: int = 3,
) -> Path:
    """A dense test model on ``[N, 3, H, W]`` at 1/``stride`` resolution: ``depth`` = pooled
    ``relu(x[:, 0])``; ``normals`` = pooled ``x`` (3 channels); ``seg`` = logits whose class
    ``seg_class`` is pooled ``x[:, 0]`` and all others 0 (so that class wins where channel 0 > 0)."""
    from onnx import TensorProto, helper, numpy_helper

    W, H = input_wh
    C = {"depth": 1, "normals": 3, "seg": classes}[task]
    sel = np.zeros((C, 3, 1, 1), np.float32)
    if task == "normals":
        sel[np.arange(3), np.arange(3)] = 1.0
    else:
        sel[seg_class if task == "seg" else 0, 0] = 1.0
    nodes = [helper.make_node("Conv", ["x", "sel"], ["c"])]
    last = "c"
    if task == "depth":
        nodes.append(helper.make_node("Relu", ["c"], ["r"]))
        last = "r"
    nodes.append(
        helper.make_node(
            "AveragePool", [last], ["y"], kernel_shape=[stride, stride], strides=[stride, stride]
        )
    )
    graph = helper.make_graph(
        nodes,
        task,
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, H, W])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", C, H // stride, W // stride])],
        [numpy_helper.from_array(sel, "sel")],
    )
    return _save(graph, path)
