"""The top-down 2D pipeline shared by every runner (ONNX Runtime, torch):

frames → person box → padded fixed-aspect crop (affine warp) → normalise → batched inference →
decode (heatmap / SimCC) → confidence → inverse affine → image px.

A runner is any callable ``runner(x [n, 3, H, W] float32) -> list[np.ndarray]`` (the model's
outputs, batch first) with attributes ``input_wh`` ((W, H) when the model fixes it, else None)
and ``path``. :class:`TopDownModel` is a :class:`~mvbench.sources.ModelSource`: in ``mvbench
evaluate`` it decodes only the sampled frames of ``<recording>/videos/<camera>.mp4``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

import numpy as np
from jaxtyping import Float, Int, UInt8

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.models.affine import (
    apply_affine,
    crop_images,
    invert_affine,
    padded_boxes,
    warp_matrices,
)
from mvbench.models.config import PoseConfig
from mvbench.models.decoders import decode_heatmap, decode_simcc, output_to_input

if TYPE_CHECKING:
    from mvbench.cohort import Recording
    from mvbench.models.boxes import BoxFn


def normalise(crops: UInt8[np.ndarray, "n h w 3"], mean: Sequence[float], std: Sequence[float],
              rgb: bool) -> Float[np.ndarray, "n 3 h w"]:
    """``crops [N, H, W, 3]`` uint8 BGR → ``[N, 3, H, W]`` float32 ``(pixel − mean) / std`` (0–255 units).

    Through a 256-entry table per channel: one gather per channel instead of a float conversion,
    a subtraction, a division and a transpose of the whole batch.
    """
    lut = (np.arange(256, dtype=np.float32)[None] - np.asarray(mean, np.float32)[:, None]) \
        / np.asarray(std, np.float32)[:, None]
    out = np.empty((crops.shape[0], 3, crops.shape[1], crops.shape[2]), np.float32)
    for k in range(3):  # model channel k reads frame channel 2 − k when feeding RGB
        np.take(lut[k], crops[..., 2 - k if rgb else k], out=out[:, k])
    return out


def iter_frames(path: str | Path, frame_index: Int[np.ndarray, " frames"] | None = None,
                ) -> Iterator[tuple[int, UInt8[np.ndarray, "h w 3"]]]:
    """``(frame number, BGR image)`` for ``frame_index`` (None = every frame) of a video."""
    from mvbench.sources.video import read_frames

    if frame_index is not None:
        yield from read_frames(path, frame_index)
        return
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(path, "video not found or unreadable")
    try:
        f = 0
        while True:
            ok, image = cap.read()
            if not ok:
                return
            yield f, image
            f += 1
    finally:
        cap.release()


class TopDownModel:
    """A top-down 2D model: the pipeline above around one runner.

    Args:
        name: table label.
        runner: see the module docstring.
        config: crop, normalisation and decoding settings.
        boxes: a box source (:mod:`mvbench.models.boxes`), used by :meth:`predict`.
        spec: the spec text (part of the fingerprint).
    """

    def __init__(self, name: str, runner: Callable, config: PoseConfig, boxes: Any = None, spec: str = "") -> None:
        self.name, self.runner, self.boxes, self.spec = name, runner, boxes, spec
        path = getattr(runner, "path", None)
        if config.layout is None:
            raise InputError(path, "model spec needs layout=NAME or preset=NAME (the output's keypoint layout)")
        fixed = getattr(runner, "input_wh", None)
        if config.input_wh is None and fixed is None:
            raise InputError(path, "the model's input size is not fixed in the graph: give input=WxH")
        if config.input_wh is not None and fixed is not None and tuple(config.input_wh) != tuple(fixed):
            raise InputError(path, f"input={config.input_wh[0]}x{config.input_wh[1]} but the model takes "
                                   f"{fixed[0]}x{fixed[1]} (W x H)")
        import dataclasses

        self.config = dataclasses.replace(config, input_wh=tuple(config.input_wh or fixed))

    @property
    def n_joints(self) -> int:
        """Keypoints of the declared layout (looked up late: a cohort's ``layouts/`` may define it)."""
        from mvbench.layouts import LAYOUTS

        if self.config.layout not in LAYOUTS:
            raise InputError(getattr(self.runner, "path", None), f"unknown layout {self.config.layout!r} "
                                                                 f"(known: {', '.join(sorted(LAYOUTS))})")
        return len(LAYOUTS[self.config.layout])

    # -- the pipeline ------------------------------------------------------------------------
    def infer(self, images: UInt8[np.ndarray, "n h w 3"] | Sequence[UInt8[np.ndarray, "h w 3"]],
              bbox: Float[np.ndarray, "n 4"]) -> Float[np.ndarray, "n joints 3"]:
        """``images [N, H, W, 3]`` uint8 BGR (an array or a list of frames), ``bbox [N, 4]`` image px (NaN = no person) →
        ``[N, J, 3]`` float32 keypoints (x, y image px, confidence)."""
        cfg = self.config
        centre, size = padded_boxes(bbox, cfg.padding, cfg.crop_aspect)
        M = warp_matrices(centre, size, cfg.input_wh, cfg.coords)
        x = normalise(crop_images(images, M, cfg.input_wh), cfg.mean, cfg.std, cfg.rgb)
        outs = [self._run(x[i:i + cfg.batch]) for i in range(0, len(x), cfg.batch)]
        outs = [np.concatenate(o, axis=0) for o in zip(*outs)] if outs else []
        xy, conf, grid = self._decode(outs, len(x))
        xy = apply_affine(invert_affine(M), output_to_input(xy, grid, cfg.input_wh, cfg.coords))
        no_box = ~np.isfinite(M).all(axis=(1, 2))
        xy[no_box] = np.nan
        conf[no_box] = 0.0
        conf = np.where(np.isfinite(xy).all(axis=-1), conf, 0.0)
        return np.concatenate([xy, conf[..., None]], axis=-1).astype(np.float32)

    def _run(self, x: np.ndarray) -> list[np.ndarray]:
        outs = self.runner(x)
        return [np.asarray(o) for o in outs]

    def _decode(self, outs: list[np.ndarray], n: int):
        cfg, path = self.config, getattr(self.runner, "path", None)
        four = [o for o in outs if o.ndim == 4]
        three = [o for o in outs if o.ndim == 3]
        decoder = cfg.decoder or ("heatmap" if four else "simcc" if len(three) >= 2 else None)
        shapes = ", ".join(str(tuple(o.shape)) for o in outs)
        if decoder == "heatmap":
            if not four:
                raise InputError(path, f"decoder=heatmap needs a (N, J, h, w) output; the model gives {shapes}")
            hm = four[0]
            self._check(hm, n, shapes)
            xy, conf = decode_heatmap(hm, cfg.refine, cfg.blur)
            return xy, conf, (hm.shape[3], hm.shape[2])
        if decoder == "simcc":
            if len(three) < 2:
                raise InputError(path, f"decoder=simcc needs two (N, J, bins) outputs; the model gives {shapes}")
            sx, sy = three[:2]
            self._check(sx, n, shapes)
            self._check(sy, n, shapes)
            xy, conf = decode_simcc(sx, sy)
            return xy, conf, (cfg.input_wh[0] * cfg.split, cfg.input_wh[1] * cfg.split)
        raise InputError(path, f"cannot tell the decoder from the outputs {shapes}: give decoder=heatmap|simcc")

    def _check(self, out: np.ndarray, n: int, shapes: str) -> None:
        if out.shape[0] != n or out.shape[1] != self.n_joints:
            raise InputError(getattr(self.runner, "path", None),
                             f"model outputs {shapes} for {n} crop(s): {out.shape[1]} keypoints, but layout "
                             f"{self.config.layout} has {self.n_joints}")

    # -- video -------------------------------------------------------------------------------
    def run_video(self, video: str | Path, box_fn: BoxFn, frame_index: Int[np.ndarray, " frames"] | None = None,
                  on_batch: Callable[[int], None] | None = None) -> KeypointSet | None:
        """Run on ``frame_index`` (None = all) of ``video``; frames are decoded and inferred in
        chunks of ``batch`` so memory stays flat on long videos.

        Returns:
            the keypoints with ``bbox`` (the person boxes used), or None when no frame was read.
        """
        frames, kps, boxes, chunk = [], [], [], []

        def flush():
            numbers = np.array([f for f, _ in chunk], dtype=np.int64)
            images = [im for _, im in chunk]  # not stacked: a copy of N full frames costs as much as decoding
            b = np.asarray(box_fn(numbers, images), dtype=np.float64).reshape(len(numbers), -1)[:, :4]
            kps.append(self.infer(images, b))
            boxes.append(b.astype(np.float32))
            frames.append(numbers)
            if on_batch is not None:
                on_batch(len(numbers))
            chunk.clear()

        for item in iter_frames(video, frame_index):
            chunk.append(item)
            if len(chunk) >= max(self.config.batch, 1):
                flush()
        if chunk:
            flush()
        if not frames:
            return None
        return KeypointSet(np.concatenate(kps), np.concatenate(frames), self.config.layout,
                           bbox=np.concatenate(boxes))

    def predict(self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]) -> KeypointSet | None:
        """The sampled frames of ``<recording>/videos/<camera>.mp4``; None without that video."""
        from mvbench.layouts import use_cohort_layouts

        use_cohort_layouts(recording.session.cohort_root)  # also in worker processes
        path = recording.video_path(camera)
        if not path.exists():
            return None
        return self.run_video(path, self.boxes.for_camera(recording, camera), frame_index)

    def fingerprint(self, recording: Recording) -> str:
        h = hashlib.sha1(self.spec.encode())
        h.update(getattr(self.runner, "fingerprint", "").encode())
        if self.boxes is not None and callable(getattr(self.boxes, "fingerprint", None)):
            h.update(self.boxes.fingerprint(recording).encode())
        return h.hexdigest()
