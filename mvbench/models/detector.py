"""Person boxes from a YOLO-style ONNX detector (``--boxes detector.onnx``).

The frame is letterboxed to the detector's square input (aspect kept, grey 114 padding, RGB,
0–1 — the Ultralytics export convention). The output is ``[1, 4 + classes, anchors]`` (YOLOv8 /
v11 layout; ``[1, anchors, 4 + classes]`` is transposed): box centre, size in input px, then
class scores. Candidates of the ``person`` class (``class_id``, 0 in COCO) above ``score_min``
go through non-maximum suppression (IoU ``iou_max``); every survivor is a person (best first, at
most ``max_people``), mapped back through the letterbox, with its score. Which one is the infant is
not decided here. No candidate → a frame of NaN boxes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int, UInt8

from mvbench import _digest
from mvbench.errors import InputError
from mvbench.validation._keypoints import MAX_PEOPLE

if TYPE_CHECKING:
    from mvbench.cohort import Recording
    from mvbench.models.boxes import BoxFn


def nms(
    boxes: Float[np.ndarray, "a 4"], scores: Float[np.ndarray, " a"], iou_max: float = 0.45
) -> Int[np.ndarray, " kept"]:
    """Indices kept by greedy non-maximum suppression, best first (``boxes [A, 4]`` x0 y0 x1 y1)."""
    order = np.argsort(-scores, kind="stable")
    b = boxes[order]
    area = np.prod(np.maximum(b[:, 2:] - b[:, :2], 0), axis=1)
    lt = np.maximum(b[:, None, :2], b[None, :, :2])
    rb = np.minimum(b[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.maximum(rb - lt, 0), axis=-1)
    iou = inter / np.maximum(area[:, None] + area[None] - inter, 1e-12)
    keep = np.ones(len(b), bool)
    for i in range(len(b)):  # greedy by nature; each step is a vector operation over the rest
        if keep[i]:
            keep[i + 1 :] &= iou[i, i + 1 :] <= iou_max
    return order[keep]


def letterbox(
    image: UInt8[np.ndarray, "h w 3"],
    size_wh: tuple[int, int],
) -> tuple[UInt8[np.ndarray, "hi wi 3"], float, Float[np.ndarray, " 2"]]:
    """``image [H, W, 3]`` → ``(canvas [h, w, 3], scale, pad [2])``: input px = image px·scale + pad."""
    import cv2

    H, W = image.shape[:2]
    w, h = size_wh
    r = min(w / W, h / H)
    nw, nh = int(round(W * r)), int(round(H * r))
    pad = np.array([(w - nw) / 2, (h - nh) / 2])
    canvas = np.full((h, w, 3), 114, np.uint8)
    x0, y0 = int(round(pad[0] - 0.1)), int(round(pad[1] - 0.1))
    canvas[y0 : y0 + nh, x0 : x0 + nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return canvas, r, np.array([x0, y0], float)


class DetectorBoxes:
    """A box source running a YOLO-style detector on the frames (module docstring)."""

    def __init__(
        self,
        path: str | Path,
        class_id: int = 0,
        score_min: float = 0.25,
        iou_max: float = 0.45,
        provider: str = "auto",
        max_people: int = MAX_PEOPLE,
        device_index: int = 0,
    ) -> None:
        from mvbench.models.onnx_runner import OnnxRunner

        self.runner = OnnxRunner(path, provider, device_index=device_index)
        if self.runner.input_wh is None:
            raise InputError(path, "detector input size is not fixed in the graph")
        self.path, self.name = self.runner.path, str(path)
        self.class_id, self.score_min, self.iou_max = class_id, score_min, iou_max
        self.max_people = int(max_people)

    def detect(
        self, image: UInt8[np.ndarray, "h w 3"]
    ) -> tuple[Float[np.ndarray, "k 4"], Float[np.ndarray, " k"]]:
        """``(boxes [K, 4] image px, scores [K])`` after NMS, best first."""
        canvas, r, pad = letterbox(image, self.runner.input_wh)
        x = np.ascontiguousarray(canvas[..., ::-1].transpose(2, 0, 1)[None], dtype=np.float32) / 255.0
        out = np.asarray(self.runner(x)[0])
        if out.ndim != 3 or out.shape[0] != 1 or min(out.shape[1:]) < 4 + self.class_id + 1:
            raise InputError(self.path, f"detector output {out.shape} is not [1, 4 + classes, anchors]")
        pred = out[0] if out.shape[1] > out.shape[2] else out[0].T  # [A, 4 + nc]
        scores = pred[:, 4 + self.class_id]
        ok = scores >= self.score_min
        cxcywh, scores = pred[ok, :4].astype(np.float64), scores[ok].astype(np.float64)
        boxes = np.concatenate([cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], axis=1)
        keep = nms(boxes, scores, self.iou_max)
        boxes = (boxes[keep] - np.tile(pad, 2)) / r
        return boxes, scores[keep]

    def for_camera(self, recording: Recording, camera: str) -> BoxFn:
        def fn(frames: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
            """``[T, P, 5]`` (x0 y0 x1 y1 score; P = the most people in one of these frames, ≥ 1)."""
            if images is None:
                raise InputError(self.path, "a detector needs the frames")
            found = [self.detect(image) for image in images]
            P = max([min(len(b), self.max_people) for b, _ in found] + [1])
            out = np.full((len(frames), P, 5), np.nan)
            for i, (b, s) in enumerate(found):
                n = min(len(b), P)
                out[i, :n, :4], out[i, :n, 4] = b[:n], s[:n]
            return out

        return fn

    def fingerprint(self, recording: Recording, camera: str | None = None) -> str:
        # SHA-1: a box source's fingerprint is kept in the prediction files (mvbench.models.predict)
        return _digest.key(
            f"{self.runner.fingerprint}:{self.class_id}:{self.score_min}:{self.iou_max}:{self.max_people}",
            algorithm="sha1",
        )
