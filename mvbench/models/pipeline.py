"""The top-down pipeline on one video, in three threads that keep the model busy:

1. **decode** (:func:`mvbench.video.decode_ahead`): the next frames are decoded while the rest runs;
2. **prepare** (the calling thread): person boxes for a chunk of ``batch`` frames, then the crops of
   every person box (affine warp) normalised into batches of exactly ``batch`` crops, across frame
   boundaries, so batch N + 1 is cut while batch N runs;
3. **infer** (its own thread): the runner on one batch at a time, in order.

The calling thread also turns finished outputs into keypoints (heatmap / SimCC decoding, inverse
affine) as they arrive. FFmpeg, OpenCV's warps and ONNX Runtime / torch release the GIL, so the
stages overlap on several cores. Batches are cut in a fixed order from the frames and boxes alone,
never from timing, so the result is the same bit for bit as :meth:`TopDownModel.infer` on the same
crops (``tests/test_models.py``).

Only boxes with finite coordinates are cropped and run; the keypoints of a missing box are NaN
with confidence 0.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING, Callable

import numpy as np

from mvbench.errors import InputError

if TYPE_CHECKING:
    from mvbench.models.boxes import BoxFn
    from mvbench.models.topdown import TopDownModel

_STOP = object()


@dataclasses.dataclass
class VideoResult:
    """What the pipeline found in one video.

    Attributes:
        frame_index: ``[T]`` the frames read.
        keypoints: ``[T, P, J, 3]`` float32 image px and confidence (NaN, 0 where no box).
        boxes: ``[T, P, 4]`` float32 the boxes used (NaN where none).
        scores: ``[T, P]`` float32 the box source's scores, or None when it gives none.
        multi: the box source gave several people per frame (``[T, P, …]`` boxes), else one.
    """

    frame_index: np.ndarray
    keypoints: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray | None
    multi: bool


@dataclasses.dataclass
class _Chunk:
    numbers: np.ndarray
    boxes: np.ndarray  # [n, P, w]
    keypoints: np.ndarray  # [n, P, J, 3]
    pending: int = 0


def _chunks(frames: Iterator[tuple[int, np.ndarray]], size: int) -> Iterator[list[tuple[int, np.ndarray]]]:
    chunk: list = []
    for item in frames:
        chunk.append(item)
        if len(chunk) >= size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def box_array(raw, n: int, where) -> tuple[np.ndarray, bool]:
    """A box function's answer for ``n`` frames → ``([n, P, w] float64, several people?)``.

    Raises:
        InputError: not ``[n, 4|5]`` or ``[n, P, 4|5]``.
    """
    b = np.asarray(raw, dtype=np.float64)
    if b.ndim not in (2, 3) or b.shape[0] != n or b.shape[-1] not in (4, 5):
        raise InputError(
            where, f"person boxes for {n} frame(s) have shape {b.shape}; expected ({n}, 4|5) or ({n}, P, 4|5)"
        )
    return (b if b.ndim == 3 else b[:, None]), b.ndim == 3


class _Inference(threading.Thread):
    """Runs ``forward`` on each queued batch, in order; results (or the first error) to ``done``."""

    def __init__(self, forward: Callable[[np.ndarray], list[np.ndarray]]) -> None:
        super().__init__(name="mvbench-infer", daemon=True)
        self.forward, self.todo, self.done = forward, queue.Queue(maxsize=2), queue.Queue()
        self.stop = threading.Event()

    def run(self) -> None:
        while True:
            item = self.todo.get()
            if item is _STOP or self.stop.is_set():
                return
            tag, x, M = item
            try:
                self.done.put((tag, self.forward(x), M))
            except BaseException as exc:  # noqa: BLE001 - raised in the calling thread
                self.done.put((None, exc, None))
                return

    def submit(self, item) -> None:
        while True:
            if not self.is_alive():
                return  # it failed: the error is waiting in ``done``
            try:
                self.todo.put(item, timeout=0.05)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        self.stop.set()
        while self.is_alive():
            try:
                self.todo.put_nowait(_STOP)
            except queue.Full:
                try:
                    self.todo.get_nowait()
                except queue.Empty:
                    pass
            self.join(timeout=0.05)


def run_pipeline(
    model: TopDownModel,
    frames: Iterator[tuple[int, np.ndarray]],
    box_fn: BoxFn,
    on_batch: Callable[[int], None] | None = None,
) -> VideoResult | None:
    """Run ``model`` on ``frames`` (``(number, BGR image)``, e.g. decoded ahead) with ``box_fn``'s
    boxes (module docstring); None when ``frames`` is empty.

    Args:
        on_batch: called with the number of frames each time a chunk of frames is finished.
    """
    B = max(int(model.config.batch), 1)
    where = getattr(model.runner, "path", None)
    worker = _Inference(model.forward)
    worker.start()
    chunks: list[_Chunk] = []
    pending: list[tuple[int, int, int, np.ndarray, np.ndarray]] = []  # chunk, row, slot, image, box
    state = {"outstanding": 0, "reported": 0, "multi": None, "scored": False}

    def submit(items) -> None:
        bbox = np.stack([it[4] for it in items])
        x, M = model.crops([it[3] for it in items], bbox)
        worker.submit(([(c, r, p) for c, r, p, _, _ in items], x, M))
        state["outstanding"] += 1

    def collect(block: bool) -> None:
        while state["outstanding"]:
            try:
                tag, outs, M = worker.done.get() if block else worker.done.get_nowait()
            except queue.Empty:
                return
            if tag is None:
                raise outs
            state["outstanding"] -= 1
            kp = model.keypoints_from(outs, M)
            for (c, r, p), k in zip(tag, kp):
                chunks[c].keypoints[r, p] = k
                chunks[c].pending -= 1
            report()

    def report() -> None:
        while state["reported"] < len(chunks) and chunks[state["reported"]].pending == 0:
            if on_batch is not None:
                on_batch(len(chunks[state["reported"]].numbers))
            state["reported"] += 1

    J = None
    try:
        for chunk in _chunks(frames, B):
            numbers = np.array([f for f, _ in chunk], dtype=np.int64)
            images = [im for _, im in chunk]
            boxes, multi = box_array(box_fn(numbers, images), len(numbers), where)
            if state["multi"] is None:
                state["multi"], state["scored"] = multi, boxes.shape[-1] == 5
            elif multi != state["multi"]:
                raise InputError(where, "the person boxes switched between one and several people per frame")
            J = J or model.n_joints
            kp = np.full(boxes.shape[:2] + (J, 3), np.nan, dtype=np.float32)
            kp[..., 2] = 0.0
            ok = np.isfinite(boxes[..., :4]).all(axis=-1)
            chunks.append(_Chunk(numbers, boxes, kp, int(ok.sum())))
            for r, p in np.argwhere(ok):
                pending.append((len(chunks) - 1, int(r), int(p), images[r], boxes[r, p, :4]))
                if len(pending) == B:
                    submit(pending)
                    pending = []
            collect(block=False)
            report()
        if pending:
            submit(pending)
        collect(block=True)
    finally:
        worker.close()
        close = getattr(frames, "close", None)
        if close is not None:  # stops a decode-ahead thread now, also when a stage failed
            close()
    if not chunks:
        return None
    P = max(c.boxes.shape[1] for c in chunks)

    def padded(a: np.ndarray, fill: float = np.nan) -> np.ndarray:
        out = np.full((a.shape[0], P) + a.shape[2:], fill, dtype=np.float32)
        out[:, : a.shape[1]] = a
        return out

    keypoints = np.concatenate([padded(c.keypoints) for c in chunks])
    keypoints[np.isnan(keypoints[..., 0]), 2] = 0.0
    boxes = np.concatenate([padded(c.boxes) for c in chunks])
    return VideoResult(
        np.concatenate([c.numbers for c in chunks]),
        keypoints,
        boxes[..., :4],
        boxes[..., 4] if state["scored"] else None,
        bool(state["multi"]),
    )
