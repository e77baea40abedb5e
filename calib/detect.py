"""Board detection over many cameras' frames, in parallel.

Work is split into (camera, chunk of frames) tasks run on a thread pool: OpenCV's decoding and
detection release the GIL, so threads scale across cores without pickling images.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import os
from typing import Callable, Mapping

import cv2
import numpy as np

from calib.boards import Board
from calib.frames import FrameSource, sample_indices


@dataclasses.dataclass
class Detections:
    """Corners of one board in every camera's sampled frames.

    Attributes:
        names: ``[C]`` camera names.
        sizes: ``[C]`` image ``(width, height)``.
        frames: ``[F]`` frame indices searched (shared by all cameras).
        corners: ``[C, F, N, 2]`` pixels; NaN where a corner was not found (or the view was
            dropped as unusable: fewer than ``board.min_corners`` corners, or all on one line).
        searched: ``[C]`` frames actually read per camera.
        partial: ``[C]`` frames where something board-like was seen but no corners came out.
    """

    names: list[str]
    sizes: list[tuple[int, int]]
    frames: np.ndarray
    corners: np.ndarray
    searched: np.ndarray
    partial: np.ndarray

    @property
    def seen(self) -> np.ndarray:
        """``[C, F]`` bool: the board was detected (enough corners) in camera c at frame f."""
        return np.isfinite(self.corners[..., 0]).any(axis=-1)


def _detect_chunk(board: Board, source: FrameSource, indices: np.ndarray):
    out = {}
    n_partial = 0
    n_read = 0
    for i, gray in source.read(indices):
        n_read += 1
        corners, partial = board.detect(gray)
        n_partial += bool(partial)
        if board.usable(corners):
            out[i] = corners
    return out, n_read, n_partial


def detect_all(board: Board, sources: Mapping[str, FrameSource], max_frames: int | None = None,
               workers: int | None = None, chunk: int = 64,
               progress: Callable[[int], None] | None = None) -> Detections:
    """Detect ``board`` in every camera's frames.

    Args:
        board: the target.
        sources: camera name → frame source, in rig order.
        max_frames: sample at most this many frames, spread evenly over the shortest source.
        workers: thread count (default: CPU count); 1 runs sequentially in this thread.
        chunk: frames per task (a video chunk is decoded sequentially).
        progress: called with the number of frames just finished, for progress bars.

    Returns:
        :class:`Detections`.
    """
    names = list(sources)
    n_total = min(s.n_frames for s in sources.values())
    frames = sample_indices(n_total, max_frames)
    F, C, N = len(frames), len(names), board.n_corners
    corners = np.full((C, F, N, 2), np.nan)
    searched = np.zeros(C, np.int64)
    partial = np.zeros(C, np.int64)
    pos = {int(f): k for k, f in enumerate(frames)}
    tasks = [(c, frames[a:a + chunk]) for c in range(C) for a in range(0, F, chunk)]
    workers = workers or os.cpu_count() or 1

    def collect(c, idx, result):
        found, n_read, n_partial = result
        searched[c] += n_read
        partial[c] += n_partial
        for i, pts in found.items():
            corners[c, pos[i]] = pts
        if progress is not None:
            progress(len(idx))

    if workers == 1:
        for c, idx in tasks:
            collect(c, idx, _detect_chunk(board, sources[names[c]], idx))
    else:
        prev = cv2.getNumThreads()
        cv2.setNumThreads(1)  # parallelism comes from the pool; nested OpenCV threads only contend
        try:
            with cf.ThreadPoolExecutor(max_workers=workers) as pool:
                futs = {pool.submit(_detect_chunk, board, sources[names[c]], idx): (c, idx) for c, idx in tasks}
                for fut in cf.as_completed(futs):
                    c, idx = futs[fut]
                    collect(c, idx, fut.result())
        finally:
            cv2.setNumThreads(prev)
    return Detections(names, [sources[n].size for n in names], frames, corners, searched, partial)


def detect_images(board: Board, images: Mapping[str, list[np.ndarray]], workers: int | None = None) -> Detections:
    """Detect ``board`` in in-memory frames (camera name → list of grey ``[H, W]`` uint8 frames,
    frame-synchronised) — the path tests and synthetic pipelines take without a video codec."""
    names = list(images)
    F = min(len(v) for v in images.values())
    C, N = len(names), board.n_corners
    corners = np.full((C, F, N, 2), np.nan)
    partial = np.zeros(C, np.int64)

    def one(c):
        for f in range(F):
            pts, part = board.detect(images[names[c]][f])
            partial[c] += bool(part)
            if board.usable(pts):
                corners[c, f] = pts

    with cf.ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        list(pool.map(one, range(C)))
    sizes = [(images[n][0].shape[1], images[n][0].shape[0]) for n in names]
    return Detections(names, sizes, np.arange(F), corners, np.full(C, F, np.int64), partial)
