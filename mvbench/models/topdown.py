"""The top-down 2D pipeline shared by every runner (ONNX Runtime, torch):

frames → person boxes → padded fixed-aspect crop per box (affine warp) → normalise → batched
inference → decode (heatmap / SimCC) → confidence → inverse affine → image px.

On a video the stages run in three threads (:mod:`mvbench.models.pipeline`); :meth:`TopDownModel.infer`
runs the same steps in order on frames already in memory, with the same result bit for bit.

A runner is any callable ``runner(x [n, 3, H, W] float32) -> list[np.ndarray]`` (the model's
outputs, batch first) with attributes ``input_wh`` ((W, H) when the model fixes it, else None)
and ``path``; optional ones: ``fingerprint`` (its weights' content digest), ``device_used`` (what
it runs on, in words) and ``prefers_fixed_batch`` (pad the last batch). :class:`TopDownModel` is a
:class:`~mvbench.sources.ModelSource`: in ``mvbench evaluate`` it decodes only the sampled frames of
``<recording>/videos/<camera>.mp4``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

import numpy as np
from jaxtyping import Float, Int, UInt8

from mvbench import _digest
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
    from mvbench.models.pipeline import VideoResult


def normalise(
    crops: UInt8[np.ndarray, "n h w 3"], mean: Sequence[float], std: Sequence[float], rgb: bool
) -> Float[np.ndarray, "n 3 h w"]:
    """``crops [N, H, W, 3]`` uint8 BGR → ``[N, 3, H, W]`` float32 ``(pixel − mean) / std`` (0–255 units).

    Through a 256-entry table per channel: one gather per channel instead of a float conversion,
    a subtraction, a division and a transpose of the whole batch.
    """
    lut = (np.arange(256, dtype=np.float32)[None] - np.asarray(mean, np.float32)[:, None]) / np.asarray(
        std, np.float32
    )[:, None]
    out = np.empty((crops.shape[0], 3, crops.shape[1], crops.shape[2]), np.float32)
    for k in range(3):  # model channel k reads frame channel 2 − k when feeding RGB
        np.take(lut[k], crops[..., 2 - k if rgb else k], out=out[:, k])
    return out


def iter_frames(
    path: str | Path,
    frame_index: Int[np.ndarray, " frames"] | None = None,
    *,
    backend: str = "opencv",
    threads: int = 0,
) -> Iterator[tuple[int, UInt8[np.ndarray, "h w 3"]]]:
    """``(frame number, BGR image)`` for ``frame_index`` (None = every frame) of a video
    (:func:`mvbench.video.read_video`)."""
    from mvbench.video import read_video

    return read_video(path, frame_index, backend=backend, threads=threads)


class TopDownModel:
    """A top-down 2D model: the pipeline above around one runner.

    Args:
        name: table label.
        runner: see the module docstring.
        config: crop, normalisation and decoding settings.
        boxes: a box source (:mod:`mvbench.models.boxes`), used by :meth:`predict`.
        spec: the spec text (part of the fingerprint).
    """

    def __init__(
        self, name: str, runner: Callable, config: PoseConfig, boxes: Any = None, spec: str = ""
    ) -> None:
        self.name, self.runner, self.boxes, self.spec = name, runner, boxes, spec
        path = getattr(runner, "path", None)
        if config.layout is None:
            raise InputError(
                path, "model spec needs layout=NAME or preset=NAME (the output's keypoint layout)"
            )
        fixed = getattr(runner, "input_wh", None)
        if config.input_wh is None and fixed is None:
            raise InputError(path, "the model's input size is not fixed in the graph: give input=WxH")
        if config.input_wh is not None and fixed is not None and tuple(config.input_wh) != tuple(fixed):
            raise InputError(
                path,
                f"input={config.input_wh[0]}x{config.input_wh[1]} but the model takes "
                f"{fixed[0]}x{fixed[1]} (W x H)",
            )
        import dataclasses

        self.config = dataclasses.replace(config, input_wh=tuple(config.input_wh or fixed))

    @property
    def n_joints(self) -> int:
        """Keypoints of the declared layout (looked up late: a cohort's ``layouts/`` may define it)."""
        from mvbench.layouts import LAYOUTS

        if self.config.layout not in LAYOUTS:
            raise InputError(
                getattr(self.runner, "path", None),
                f"unknown layout {self.config.layout!r} (known: {', '.join(sorted(LAYOUTS))})",
            )
        return len(LAYOUTS[self.config.layout])

    # -- the pipeline ------------------------------------------------------------------------
    @property
    def pad(self) -> bool:
        """Whether every inference call gets exactly ``batch`` crops (config ``pad``, else the runner's
        preference)."""
        if self.config.pad is not None:
            return self.config.pad
        return bool(getattr(self.runner, "prefers_fixed_batch", False))

    @property
    def device_used(self) -> str:
        """What the model runs on, in words (the runner's ``device_used``)."""
        return str(getattr(self.runner, "device_used", type(self.runner).__name__))

    def crops(
        self,
        images: Sequence[UInt8[np.ndarray, "h w 3"]],
        bbox: Float[np.ndarray, "n 4"],
    ) -> tuple[Float[np.ndarray, "n 3 h w"], Float[np.ndarray, "n 2 3"]]:
        """One image per box and ``bbox [n, 4]`` → the normalised crops ``[n, 3, H, W]`` and their
        image → input affine maps ``[n, 2, 3]``."""
        cfg = self.config
        centre, size = padded_boxes(bbox, cfg.padding, cfg.crop_aspect)
        M = warp_matrices(centre, size, cfg.input_wh, cfg.coords)
        return normalise(crop_images(images, M, cfg.input_wh), cfg.mean, cfg.std, cfg.rgb), M

    def forward(self, x: Float[np.ndarray, "n 3 h w"]) -> list[np.ndarray]:
        """The runner on one batch of at most ``batch`` crops (padded with zeros to ``batch`` when
        :attr:`pad`); the outputs of the ``n`` real crops."""
        n, B = len(x), self.config.batch
        if self.pad and n < B:
            x = np.concatenate([x, np.zeros((B - n,) + x.shape[1:], x.dtype)])
        return [np.asarray(o)[:n] for o in self.runner(x)]

    def keypoints_from(
        self, outs: list[np.ndarray], M: Float[np.ndarray, "n 2 3"]
    ) -> Float[np.ndarray, "n joints 3"]:
        """Outputs of :meth:`forward` and the crops' maps → ``[n, J, 3]`` float32 image px, confidence."""
        cfg = self.config
        xy, conf, grid = self._decode(outs, len(M))
        xy = apply_affine(invert_affine(M), output_to_input(xy, grid, cfg.input_wh, cfg.coords))
        conf = np.where(np.isfinite(xy).all(axis=-1), conf, 0.0)
        return np.concatenate([xy, conf[..., None]], axis=-1).astype(np.float32)

    def infer(
        self,
        images: UInt8[np.ndarray, "n h w 3"] | Sequence[UInt8[np.ndarray, "h w 3"]],
        bbox: Float[np.ndarray, "n 4"],
    ) -> Float[np.ndarray, "n joints 3"]:
        """``images [N, H, W, 3]`` uint8 BGR (an array or a list of frames), ``bbox [N, 4]`` image px (NaN = no person) →
        ``[N, J, 3]`` float32 keypoints (x, y image px, confidence; NaN, 0 without a box)."""
        bbox = np.asarray(bbox, dtype=np.float64).reshape(-1, 4)
        out = np.full((len(bbox), self.n_joints, 3), np.nan, dtype=np.float32)
        out[..., 2] = 0.0
        idx = np.flatnonzero(np.isfinite(bbox).all(axis=1))
        B = max(self.config.batch, 1)
        for i in range(0, len(idx), B):
            part = idx[i : i + B]
            x, M = self.crops([images[k] for k in part], bbox[part])
            out[part] = self.keypoints_from(self.forward(x), M)
        return out

    def _decode(self, outs: list[np.ndarray], n: int):
        cfg, path = self.config, getattr(self.runner, "path", None)
        four = [o for o in outs if o.ndim == 4]
        three = [o for o in outs if o.ndim == 3]
        decoder = cfg.decoder or ("heatmap" if four else "simcc" if len(three) >= 2 else None)
        shapes = ", ".join(str(tuple(o.shape)) for o in outs)
        if decoder == "heatmap":
            if not four:
                raise InputError(
                    path, f"decoder=heatmap needs a (N, J, h, w) output; the model gives {shapes}"
                )
            hm = four[0]
            self._check(hm, n, shapes)
            xy, conf = decode_heatmap(hm, cfg.refine, cfg.blur)
            return xy, conf, (hm.shape[3], hm.shape[2])
        if decoder == "simcc":
            if len(three) < 2:
                raise InputError(
                    path, f"decoder=simcc needs two (N, J, bins) outputs; the model gives {shapes}"
                )
            sx, sy = three[:2]
            self._check(sx, n, shapes)
            self._check(sy, n, shapes)
            xy, conf = decode_simcc(sx, sy)
            return xy, conf, (cfg.input_wh[0] * cfg.split, cfg.input_wh[1] * cfg.split)
        raise InputError(
            path, f"cannot tell the decoder from the outputs {shapes}: give decoder=heatmap|simcc"
        )

    def _check(self, out: np.ndarray, n: int, shapes: str) -> None:
        if out.shape[0] != n or out.shape[1] != self.n_joints:
            raise InputError(
                getattr(self.runner, "path", None),
                f"model outputs {shapes} for {n} crop(s): {out.shape[1]} keypoints, but layout "
                f"{self.config.layout} has {self.n_joints}",
            )

    # -- video -------------------------------------------------------------------------------
    def process_video(
        self,
        video: str | Path,
        box_fn: BoxFn,
        frame_index: Int[np.ndarray, " frames"] | None = None,
        on_batch: Callable[[int], None] | None = None,
    ) -> VideoResult | None:
        """Run on ``frame_index`` (None = all) of ``video`` through the threaded pipeline
        (:mod:`mvbench.models.pipeline`); memory stays flat on long videos. None when no frame was read."""
        from mvbench.models.pipeline import run_pipeline
        from mvbench.video import decode_ahead

        cfg = self.config
        frames = iter_frames(video, frame_index, backend=cfg.video, threads=cfg.video_threads)
        return run_pipeline(self, decode_ahead(frames, depth=max(cfg.batch, 2)), box_fn, on_batch)

    def run_video(
        self,
        video: str | Path,
        box_fn: BoxFn,
        frame_index: Int[np.ndarray, " frames"] | None = None,
        on_batch: Callable[[int], None] | None = None,
    ) -> KeypointSet | None:
        """:meth:`process_video` as a :class:`KeypointSet`: the single-person form ``(T, J, 3)`` with
        ``bbox (T, 4)`` when ``box_fn`` gives one box per frame, else the several-people form
        ``(T, P, J, 3)``, ``bbox (T, P, 4)``. None when no frame was read."""
        r = self.process_video(video, box_fn, frame_index, on_batch)
        if r is None:
            return None
        if r.multi:
            return KeypointSet(r.keypoints, r.frame_index, self.config.layout, bbox=r.boxes)
        return KeypointSet(r.keypoints[:, 0], r.frame_index, self.config.layout, bbox=r.boxes[:, 0])

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]
    ) -> KeypointSet | None:
        """The sampled frames of ``<recording>/videos/<camera>.mp4``; None without that video."""
        from mvbench.layouts import use_cohort_layouts

        use_cohort_layouts(recording.session.cohort_root)  # also in worker processes
        path = recording.video_path(camera)
        if not path.exists():
            return None
        return self.run_video(path, self.boxes.for_camera(recording, camera), frame_index)

    def fingerprint(self, recording: Recording, camera: str | None = None) -> str:
        """A digest of the spec, the weights' content and the boxes' content (of one camera, or all)."""
        boxes = ""
        if self.boxes is not None and callable(getattr(self.boxes, "fingerprint", None)):
            boxes = self.boxes.fingerprint(recording, camera)
        return _digest.key(self.spec, "|", getattr(self.runner, "fingerprint", ""), "|", boxes)
