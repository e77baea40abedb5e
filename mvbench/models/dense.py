"""Dense top-down models (Sapiens depth / pointmap, surface normals, body-part segmentation).

The same crop as the pose pipeline (person box, padding 1.25, aspect 0.75, the ``centre`` pixel
convention: pixel centres at integers), resampled to the model's input, normalised and run in batches; the
output maps are resampled to the caller's crop size (``out_hw``, e.g. the distillation's
256×192), so every map and the keypoints share one crop.

| task      | model output               | returned ``[N, h, w, …]``                                       |
| --------- | -------------------------- | --------------------------------------------------------------- |
| ``depth`` | ``[N, 1, h, w]`` or ``[N, h, w]`` | float32 relative depth                                   |
| ``pointmap`` | ``[N, 3, h, w]``        | float32 z (the third channel) as relative depth                 |
| ``normals`` | ``[N, 3, h, w]``         | float32 unit vectors (normalised here; 0 where the output is 0) |
| ``seg``   | ``[N, C, h, w]`` logits    | int32 class = argmax (resampled logits, then argmax)            |
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from jaxtyping import Float, UInt8

from mvbench.errors import InputError
from mvbench.models.affine import crop_images, padded_boxes, warp_matrices
from mvbench.models.config import PoseConfig
from mvbench.models.topdown import normalise

if TYPE_CHECKING:
    from mvbench.models.device import Device

TASKS = ("depth", "pointmap", "normals", "seg")


def crop_matrices(
    bbox: Float[np.ndarray, "n 4"], wh: tuple[int, int], padding: float = 1.25, aspect: float = 0.75
) -> Float[np.ndarray, "n 2 3"]:
    """``[N, 2, 3]`` image → crop px for the cache's crop of ``bbox`` at ``wh`` (centre convention)."""
    centre, size = padded_boxes(bbox, padding, aspect)
    return warp_matrices(centre, size, wh, "centre")


class DenseModel:
    """One dense task on one runner (:mod:`mvbench.models.topdown` runner contract)."""

    def __init__(self, task: str, runner: Callable[[np.ndarray], Any], config: PoseConfig) -> None:
        if task not in TASKS:
            raise ValueError(task)
        self.task, self.runner, self.config = task, runner, config
        fixed = getattr(runner, "input_wh", None)
        self.input_wh = tuple(config.input_wh or fixed or ()) or None
        if self.input_wh is None:
            raise InputError(getattr(runner, "path", None), f"{task} model: give input=WxH")

    def infer(
        self,
        images: UInt8[np.ndarray, "n h w 3"] | Sequence[UInt8[np.ndarray, "h w 3"]],
        bbox: Float[np.ndarray, "n 4"],
        out_hw: tuple[int, int],
        padding: float = 1.25,
        aspect: float = 0.75,
    ) -> Float[np.ndarray, "n ..."]:
        """``images`` (N frames) and ``bbox [N, 4]`` → the task's maps at ``out_hw`` (table above)."""
        import cv2

        cfg = self.config
        M = crop_matrices(bbox, self.input_wh, padding, aspect)
        x = normalise(crop_images(images, M, self.input_wh), cfg.mean, cfg.std, cfg.rgb)
        outs = [np.asarray(self.runner(x[i : i + cfg.batch])[0]) for i in range(0, len(x), cfg.batch)]
        y = np.concatenate(outs, axis=0).astype(np.float32)
        if y.ndim == 3:
            y = y[:, None]
        want = {"depth": 1, "pointmap": 3, "normals": 3}.get(self.task)
        if (
            y.ndim != 4
            or y.shape[0] != len(x)
            or (want and y.shape[1] != want)
            or (self.task == "seg" and y.shape[1] < 2)
        ):
            need = f"(N, {want}, h, w)" if want else "(N, classes, h, w) logits"
            raise InputError(
                getattr(self.runner, "path", None), f"{self.task} model output {y.shape} is not {need}"
            )
        H, W = out_hw
        # cv2.resize samples pixel centres (half-pixel), the same convention as the crops
        maps = np.stack(
            [
                cv2.resize(
                    np.ascontiguousarray(m.transpose(1, 2, 0)), (W, H), interpolation=cv2.INTER_LINEAR
                ).reshape(H, W, -1)
                for m in y
            ]
        )  # [N, H, W, C]
        if self.task == "depth":
            return maps[..., 0]
        if self.task == "pointmap":
            return maps[..., 2]
        if self.task == "normals":
            n = np.linalg.norm(maps, axis=-1, keepdims=True)
            return np.where(n > 1e-8, maps / np.maximum(n, 1e-8), 0.0).astype(np.float32)
        return np.argmax(maps, axis=-1).astype(np.int32)


def load_dense(task: str, spec: str, device: Device | None = None) -> DenseModel:
    """``onnx:PATH[:…]`` / ``torch:PATH[:…]`` (options as for pose specs; layout/decoder unused) on
    ``device`` (``--device``; None: the spec's own)."""
    from mvbench.models.config import parse_pose_spec
    from mvbench.models.source import make_runner

    kind, path, config = parse_pose_spec(spec)
    return DenseModel(task, make_runner(kind, path, config, device), config)
