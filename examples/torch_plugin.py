"""Example plug-in: score your lab's own torch pose model with mvbench.

A lab usually has a ``torch.nn.Module`` class and a state-dict checkpoint rather than an exported
file. Wrap it as a model source with a factory and hand the factory to ``module:``::

    mvbench evaluate COHORT --out results \\
        --model "mylab=module:examples/torch_plugin.py:make_source:weights='lab_pose.pt',boxes='sapiens'"
    mvbench predict COHORT --out-source mylab --boxes keypoints:sapiens \\
        --model "module:examples/torch_plugin.py:make_source:weights='lab_pose.pt'"

The factory returns a :class:`mvbench.models.TopDownModel`: mvbench then does the person boxes,
the padded crop, the normalisation, batching, heatmap decoding and the mapping back to image
pixels, exactly as for ``onnx:`` / ``torch:`` specs; the lab supplies only the network, its
weights and its preprocessing numbers (:class:`mvbench.models.PoseConfig`). Replace
:class:`LabPoseNet` with your own module class; keep ``forward(x [N, 3, H, W]) -> heatmaps``.

To hand the model to others without this file, export it once (:func:`export`, TorchScript) and
use ``torch:FILE:input=192x256:...``.
"""

from __future__ import annotations

import numpy as np
import torch

from mvbench.models import PoseConfig, TopDownModel, resolve_boxes

INPUT_WH = (192, 256)


class LabPoseNet(torch.nn.Module):
    """Stand-in for a lab's network: a small conv net giving COCO-17 heatmaps at 1/4 resolution."""

    def __init__(self, n_joints: int = 17, width: int = 32):
        super().__init__()
        self.body = torch.nn.Sequential(
            torch.nn.Conv2d(3, width, 3, stride=2, padding=1),
            torch.nn.ReLU(),
            torch.nn.Conv2d(width, width, 3, stride=2, padding=1),
            torch.nn.ReLU(),
            torch.nn.Conv2d(width, n_joints, 1),
            torch.nn.Sigmoid(),
        )

    def forward(self, x):
        return self.body(x)


class _Runner:
    """What :class:`TopDownModel` calls: float32 ``[n, 3, H, W]`` → list of numpy outputs."""

    def __init__(self, net: torch.nn.Module, device: str):
        self.net, self.device = net.to(device).eval(), torch.device(device)
        self.input_wh, self.path, self.fingerprint = None, None, ""

    def __call__(self, x: np.ndarray) -> list[np.ndarray]:
        with torch.inference_mode():
            return [self.net(torch.from_numpy(x).to(self.device)).float().cpu().numpy()]


def make_source(
    weights: str | None = None,
    boxes: str = "sapiens",
    device: str = "cpu",
    batch: int = 16,
    name: str = "mylab",
) -> TopDownModel:
    """The lab model as a mvbench model source.

    Args:
        weights: a ``state_dict`` file (``torch.save(net.state_dict(), path)``); None keeps the
            random initialisation (only for trying the wiring).
        boxes: person boxes (``keypoints:SOURCE``, a bare source name, ``FILE.csv`` or ``FILE.onnx``).
    """
    net = LabPoseNet()
    if weights is not None:
        net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    runner = _Runner(net, device)
    if weights is not None:
        import hashlib
        from pathlib import Path

        runner.fingerprint = hashlib.sha1(Path(weights).read_bytes()).hexdigest()
    # the preprocessing the lab trained with: ImageNet mean/std in 0–255 units, RGB, padding 1.25
    config = PoseConfig(
        layout="coco17",
        input_wh=INPUT_WH,
        decoder="heatmap",
        rgb=True,
        mean=(123.675, 116.28, 103.53),
        std=(58.395, 57.12, 57.375),
        coords="mmpose",
        refine="dark",
        batch=batch,
    )
    return TopDownModel(name, runner, config, resolve_boxes(boxes), spec=f"examples/torch_plugin:{weights}")


def export(weights: str | None, out: str) -> str:
    """Trace the lab network into a TorchScript file usable as ``torch:OUT:input=192x256:...``."""
    net = LabPoseNet().eval()
    if weights is not None:
        net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    torch.jit.save(torch.jit.trace(net, torch.zeros(1, 3, INPUT_WH[1], INPUT_WH[0])), out)
    return out
