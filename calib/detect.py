"""Board detection over many cameras' frames, in parallel.

Work is split into (camera, chunk of frames) tasks run on a thread pool: OpenCV's decoding and
detection release the GIL, so threads scale across cores without pickling images. Per frame the
detector that found the board, the edge sharpness and any rejection reason are kept; in footage
with many detections (a video), views much blurrier than the camera's median are dropped
(:func:`drop_blurred`).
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

BLUR_MIN_VIEWS = 20  # cameras with fewer detections keep every view (photo sets are precious)
BLUR_FRACTION = 0.5  # views sharper than this fraction of the camera's median sharpness are kept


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
        method: ``[C, F]`` the detector that found the board (``""``: none), e.g. ``sb``,
            ``classic-scaled``, ``classic``, ``charuco``.
        sharpness: ``[C, F]`` edge sharpness of the found board (NaN: none), see
            :func:`calib.boards.edge_sharpness`.
        rejected: ``(camera, frame, reason)`` for finds that were dropped.
    """

    names: list[str]
    sizes: list[tuple[int, int]]
    frames: np.ndarray
    corners: np.ndarray
    searched: np.ndarray
    partial: np.ndarray
    method: np.ndarray | None = None
    sharpness: np.ndarray | None = None
    rejected: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        C, F = self.corners.shape[:2]
        if self.method is None:
            self.method = np.where(np.isfinite(self.corners[..., 0]).any(-1), "given", "").astype(object)
        if self.sharpness is None:
            self.sharpness = np.full((C, F), np.nan)

    def method_counts(self, c: int) -> dict[str, int]:
        """Detector → number of camera ``c``'s views it found."""
        m = self.method[c][self.seen[c]]
        return {str(k): int((m == k).sum()) for k in sorted(set(m.tolist()))}

    @property
    def seen(self) -> np.ndarray:
        """``[C, F]`` bool: the board was detected (enough corners) in camera c at frame f."""
        return np.isfinite(self.corners[..., 0]).any(axis=-1)


def _detect_one(board: Board, gray: np.ndarray):
    """``(frame result, usable)``; an unusable find gets its reason."""
    res = board.detect_frame(gray)
    found = bool(np.isfinite(res.corners[:, 0]).any())
    ok = board.usable(res.corners)
    if found and not ok:
        n = int(np.isfinite(res.corners[:, 0]).sum())
        res.reason = res.reason or (
            f"only {n} corners (fewer than {board.min_corners})"
            if n < board.min_corners
            else f"{n} corners all on one line of the board"
        )
    return res, ok


def _detect_chunk(board: Board, source: FrameSource, indices: np.ndarray):
    out = {}
    n_partial = 0
    n_read = 0
    for i, gray in source.read(indices):
        n_read += 1
        res, ok = _detect_one(board, gray)
        n_partial += bool(res.partial)
        out[i] = (res, ok)
    return out, n_read, n_partial


def _store(det_arrays, c, k, res, ok):
    corners, method, sharp, rejected, frame = det_arrays
    if ok:
        corners[c, k] = res.corners
        method[c, k] = res.method
        sharp[c, k] = res.sharpness
    elif res.reason:
        rejected.append((c, int(frame), res.reason))


def drop_blurred(
    det: "Detections", fraction: float = BLUR_FRACTION, min_views: int = BLUR_MIN_VIEWS
) -> "Detections":
    """Drop (in place) views whose sharpness is below ``fraction`` x their camera's median, in
    cameras with at least ``min_views`` detections; each is recorded in ``det.rejected``."""
    for c in range(len(det.names)):
        seen = det.seen[c]
        s = det.sharpness[c]
        ok = seen & np.isfinite(s)
        if ok.sum() < min_views:
            continue
        med = float(np.median(s[ok]))
        for k in np.where(ok & (s < fraction * med))[0]:
            det.rejected.append(
                (c, int(det.frames[k]), f"blurred (sharpness {s[k]:.3f} < {fraction:g} x median {med:.3f})")
            )
            det.corners[c, k] = np.nan
            det.method[c, k] = ""
    return det


def detect_all(
    board: Board,
    sources: Mapping[str, FrameSource],
    max_frames: int | None = None,
    workers: int | None = None,
    chunk: int = 64,
    progress: Callable[[int], None] | None = None,
) -> Detections:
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
    method = np.full((C, F), "", object)
    sharp = np.full((C, F), np.nan)
    rejected: list = []
    searched = np.zeros(C, np.int64)
    partial = np.zeros(C, np.int64)
    pos = {int(f): k for k, f in enumerate(frames)}
    tasks = [(c, frames[a : a + chunk]) for c in range(C) for a in range(0, F, chunk)]
    workers = workers or os.cpu_count() or 1

    def collect(c, idx, result):
        found, n_read, n_partial = result
        searched[c] += n_read
        partial[c] += n_partial
        for i, (res, ok) in found.items():
            _store((corners, method, sharp, rejected, i), c, pos[i], res, ok)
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
                futs = {
                    pool.submit(_detect_chunk, board, sources[names[c]], idx): (c, idx) for c, idx in tasks
                }
                for fut in cf.as_completed(futs):
                    c, idx = futs[fut]
                    collect(c, idx, fut.result())
        finally:
            cv2.setNumThreads(prev)
    rejected.sort()
    det = Detections(
        names, [sources[n].size for n in names], frames, corners, searched, partial, method, sharp, rejected
    )
    return drop_blurred(det)


def detect_images(
    board: Board, images: Mapping[str, list[np.ndarray]], workers: int | None = None
) -> Detections:
    """Detect ``board`` in in-memory frames (camera name → list of grey ``[H, W]`` uint8 frames,
    frame-synchronised) — the path tests and synthetic pipelines take without a video codec."""
    names = list(images)
    F = min(len(v) for v in images.values())
    C, N = len(names), board.n_corners
    corners = np.full((C, F, N, 2), np.nan)
    method = np.full((C, F), "", object)
    sharp = np.full((C, F), np.nan)
    rejected: list = []
    partial = np.zeros(C, np.int64)

    def one(c):
        for f in range(F):
            res, ok = _detect_one(board, images[names[c]][f])
            partial[c] += bool(res.partial)
            _store((corners, method, sharp, rejected, f), c, f, res, ok)

    with cf.ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        list(pool.map(one, range(C)))
    sizes = [(images[n][0].shape[1], images[n][0].shape[0]) for n in names]
    rejected.sort()
    det = Detections(
        names, sizes, np.arange(F), corners, np.full(C, F, np.int64), partial, method, sharp, rejected
    )
    return drop_blurred(det)


def suggest_board(board: Board, frames: list[np.ndarray]) -> tuple[Board, int] | None:
    """The neighbouring board (:meth:`Board.neighbours`, most likely mistakes first) found in
    most of ``frames`` (a few grey frames where ``board`` was found in none), with its count;
    the first found in at least half of them ends the search. None when none is found."""
    best = None
    for cand in board.neighbours():
        n = sum(bool(cand.usable(cand.detect_frame(g).corners)) for g in frames)
        if n and (best is None or n > best[1]):
            best = (cand, n)
        if best is not None and 2 * best[1] >= len(frames):
            break
    return best
