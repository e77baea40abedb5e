"""``onnx:PATH[:…]`` and ``torch:PATH[:…]`` model sources (the spec syntax: :mod:`mvbench.models.config`),
registered as the kinds ``onnx`` and ``torch`` (:mod:`mvbench.sources.registry`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mvbench.errors import InputError
from mvbench.models.boxes import resolve_boxes
from mvbench.models.config import FLAGS, parse_pose_spec
from mvbench.models.topdown import TopDownModel
from mvbench.sources.registry import register_source
from mvbench.sources.spec import Spec

if TYPE_CHECKING:
    from mvbench.models.boxes import CsvBoxes, KeypointBoxes, TriangulatedBoxes
    from mvbench.models.config import PoseConfig
    from mvbench.models.detector import DetectorBoxes
    from mvbench.models.device import Device
    from mvbench.models.onnx_runner import OnnxRunner
    from mvbench.models.torch_runner import TorchRunner


def make_runner(
    kind: str, path: str, config: PoseConfig, device: Device | None = None
) -> OnnxRunner | TorchRunner:
    """The runner for ``onnx`` or ``torch`` (the part of a spec before the first ``:``), on
    ``device`` (``--device``; None: the spec's ``provider=`` / ``device=``).

    Raises:
        InputError: another kind, or a model that cannot be loaded.
    """
    from mvbench.models.device import provider_for, torch_device_for

    if kind == "onnx":
        from mvbench.models.onnx_runner import OnnxRunner

        provider, index = provider_for(device, config.provider)
        return OnnxRunner(path, provider, config.threads, index)
    if kind == "torch":
        from mvbench.models.torch_runner import TorchRunner

        return TorchRunner(path, torch_device_for(device, config.device), config.threads)
    raise InputError(None, f"model spec {kind}:{path}: expected onnx:PATH[...] or torch:PATH[...]")


def load_pose_source(
    spec: str | Spec,
    boxes: KeypointBoxes | CsvBoxes | DetectorBoxes | TriangulatedBoxes | None = None,
    device: Device | None = None,
) -> TopDownModel:
    """Build the :class:`TopDownModel` of an ``onnx:`` / ``torch:`` spec.

    Args:
        spec: the spec text.
        boxes: a box source overriding the spec's ``boxes=`` (``mvbench predict --boxes``).
        device: ``--device`` (None: the spec's own ``provider=`` / ``device=``).

    Raises:
        InputError: a bad spec, a missing or unloadable model, torch not installed, a device that
            does not answer.
    """
    kind, path, config = parse_pose_spec(spec)
    text = spec.text if isinstance(spec, Spec) else spec
    runner = make_runner(kind, path, config, device)
    return TopDownModel(
        text, runner, config, boxes if boxes is not None else resolve_boxes(config.boxes, device), text
    )


@register_source("onnx", form="onnx:PATH[:key=value...][:rgb|bgr]", flags=FLAGS)
def onnx_pose_source(spec: Spec) -> TopDownModel:
    """``onnx:PATH[...]``: an ONNX Runtime top-down model (:func:`load_pose_source`)."""
    return load_pose_source(spec)


@register_source("torch", form="torch:PATH[:key=value...][:rgb|bgr]", flags=FLAGS)
def torch_pose_source(spec: Spec) -> TopDownModel:
    """``torch:PATH[...]``: a TorchScript or exported-program top-down model (:func:`load_pose_source`)."""
    return load_pose_source(spec)


def onnx_source(path: str | Path, **options: str) -> TopDownModel:
    """``module:``-style factory: ``onnx_source("m.onnx", preset="vitpose-256x192")``."""
    return load_pose_source(":".join(["onnx", str(path)] + [f"{k}={v}" for k, v in options.items()]))
