"""``onnx:PATH[:…]`` and ``torch:PATH[:…]`` model sources (the spec syntax: :mod:`mvbench.models.config`)."""

from __future__ import annotations

from mvbench.models.boxes import resolve_boxes
from mvbench.models.config import parse_pose_spec
from mvbench.models.topdown import TopDownModel


def load_pose_source(spec: str, boxes=None) -> TopDownModel:
    """Build the :class:`TopDownModel` of an ``onnx:`` / ``torch:`` spec.

    Args:
        spec: the spec text.
        boxes: a box source overriding the spec's ``boxes=`` (``mvbench predict --boxes``).

    Raises:
        InputError: a bad spec, a missing or unloadable model, torch not installed.
    """
    kind, path, config = parse_pose_spec(spec)
    if kind == "onnx":
        from mvbench.models.onnx_runner import OnnxRunner

        runner = OnnxRunner(path, config.provider)
    elif kind == "torch":
        from mvbench.models.torch_runner import TorchRunner

        runner = TorchRunner(path, config.device)
    else:
        raise ValueError(kind)
    return TopDownModel(spec, runner, config, boxes if boxes is not None else resolve_boxes(config.boxes), spec)


def onnx_source(path, **options) -> TopDownModel:
    """``module:``-style factory: ``onnx_source("m.onnx", preset="vitpose-256x192")``."""
    return load_pose_source(":".join(["onnx", str(path)] + [f"{k}={v}" for k, v in options.items()]))
