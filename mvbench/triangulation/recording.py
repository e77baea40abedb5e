"""A recording's cameras onto one frame axis, its triangulation onto a regular grid, and its counts.

What ``mvbench triangulate`` and ``mvbench overlay`` do around :func:`mvbench.triangulation.triangulate`:
:func:`stack_cameras` aligns per-camera keypoint sets by ``frame_index``; :func:`smooth_on_grid`
places a triangulation on the regular grid of its frames (missing frames become gaps) and smooths
it there (:func:`mvbench.triangulation.smooth_trajectories`); :func:`on_grid` moves the 2D input
onto the same grid; :func:`failure_counts` counts the failed points, leaving out joints that no
camera ever detects; :func:`diagnostics_csv` writes the per-camera table as CSV text.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.triangulation._diagnostics import CameraDiagnostics
from mvbench.triangulation._temporal import smooth_trajectories
from mvbench.triangulation._triangulate import Triangulation


def stack_cameras(
    kpsets: Mapping[str, KeypointSet],
    path_of: Callable[[str], Path],
) -> tuple[Float[np.ndarray, "cams frames joints 3"], Int[np.ndarray, " frames"], str]:
    """Align per-camera keypoint sets by ``frame_index`` into ``[C, T, J, 3]`` (float64), in the
    mapping's camera order, on the union of their frames.

    Frames missing in a camera are NaN there. Returns ``(keypoints, frame_index, layout)``.

    Raises:
        InputError: layouts differ across cameras (naming ``path_of`` the first mismatching camera).
    """
    names = list(kpsets)
    layout = kpsets[names[0]].layout
    for n in names[1:]:
        if kpsets[n].layout != layout:
            raise InputError(
                path_of(n), f"layout {kpsets[n].layout} differs from {layout} of camera {names[0]}"
            )
    frames = np.unique(np.concatenate([kpsets[n].frame_index for n in names]))
    J = kpsets[names[0]].keypoints.shape[1]
    out = np.full((len(names), len(frames), J, 3), np.nan)
    for c, n in enumerate(names):
        out[c, np.searchsorted(frames, kpsets[n].frame_index)] = kpsets[n].keypoints
    return out, frames, layout


def regular_grid(
    frames: Int[np.ndarray, " frames"],
) -> tuple[Int[np.ndarray, " grid"], Int[np.ndarray, " frames"], int]:
    """The regular grid through sorted ``frames``: step = the gcd of their spacings (1 for one frame).

    Returns:
        ``(grid, position of each frame on the grid, step)``.
    """
    frames = np.asarray(frames)
    step = int(np.gcd.reduce(np.diff(frames))) if len(frames) > 1 else 1
    grid = np.arange(frames[0], frames[-1] + 1, step) if len(frames) else frames
    pos = (frames - frames[0]) // step if len(frames) else frames
    return grid, pos, step


def on_grid(
    kp2d: Float[np.ndarray, "cams frames joints 3"],
    frames: Int[np.ndarray, " frames"],
    grid: Int[np.ndarray, " grid"],
) -> Float[np.ndarray, "cams grid joints 3"]:
    """``kp2d`` at ``frames`` placed onto ``grid`` (a superset of ``frames``; NaN where absent)."""
    out = np.full((kp2d.shape[0], len(grid)) + kp2d.shape[2:], np.nan)
    out[:, np.searchsorted(grid, frames)] = kp2d
    return out


def smooth_on_grid(
    tri: Triangulation, frames: Int[np.ndarray, " frames"], fps: float, cutoff_hz: float, max_gap_s: float
) -> tuple[Triangulation, Int[np.ndarray, " grid"]]:
    """Smooth a per-frame triangulation ``[T, J]`` on the regular grid of its ``frames``.

    Frames absent from ``frames`` become gaps (weights 0, ``n_cameras`` 0, confidence NaN) that the
    smoother fills when they are at most ``max_gap_s`` long; the grid's rate is ``fps / step``.

    Returns:
        ``(triangulation on the grid, grid)``; ``n_failed`` counts the grid's NaN points.
    """
    grid, pos, step = regular_grid(frames)
    T, J = len(grid), tri.points.shape[1]
    pts, conf = np.full((T, J, 3), np.nan), np.zeros((T, J))
    w, ncam = np.zeros((tri.weights.shape[0], T, J)), np.zeros((T, J), dtype=np.int64)
    pts[pos], conf[pos], w[:, pos], ncam[pos] = (
        tri.points,
        np.nan_to_num(tri.confidence),
        tri.weights,
        tri.n_cameras,
    )
    sm = smooth_trajectories(pts, conf, fps / step, cutoff_hz, max_gap_s)
    return dataclasses.replace(
        tri,
        points=sm,
        weights=w,
        confidence=np.where(conf > 0, conf, np.nan),
        n_cameras=ncam,
        n_failed=int(np.isnan(sm[..., 0]).sum()),
    ), grid


@dataclasses.dataclass(frozen=True)
class FailureCounts:
    """Failed points of a ``[T, J]`` triangulation over the joints some camera detects.

    Attributes:
        points: points counted (detected joints × frames).
        failed: NaN points among them.
        too_few_cameras: points with fewer than 2 usable cameras (a subset of ``failed``).
        never_detected: joints no camera detects in any frame (not counted).
        joints: all joints of the layout.
    """

    points: int
    failed: int
    too_few_cameras: int
    never_detected: int
    joints: int

    @property
    def degenerate(self) -> int:
        """Failed points that had at least 2 usable cameras."""
        return self.failed - self.too_few_cameras


def failure_counts(kp2d: Float[np.ndarray, "cams frames joints 3"], tri: Triangulation) -> FailureCounts:
    """Count ``tri``'s failed points, leaving out joints never detected in ``kp2d`` (finite pixels,
    confidence > 0, in any camera and frame; e.g. a layout's face the source does not produce)."""
    seen = (np.isfinite(kp2d[..., :2]).all(-1) & (np.nan_to_num(kp2d[..., 2]) > 0)).any(axis=(0, 1))
    T, J = tri.points.shape[:2]
    failed = np.isnan(tri.points[..., 0])[:, seen]
    # of the failed ones (a gap filled by temporal smoothing has < 2 cameras and a point)
    return FailureCounts(
        points=int(seen.sum()) * T,
        failed=int(failed.sum()),
        too_few_cameras=int((failed & (tri.n_cameras[:, seen] < 2)).sum()),
        never_detected=J - int(seen.sum()),
        joints=J,
    )


def diagnostics_csv(diag: CameraDiagnostics) -> str:
    """The per-camera table (``<source>.cameras.csv``): a header of :attr:`CameraDiagnostics.COLUMNS`,
    then one row per camera, floats with 6 significant digits, counts as integers."""
    import csv
    import io

    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(diag.COLUMNS)
    for row in diag.rows():
        wr.writerow([row[0]] + [f"{v:.6g}" if isinstance(v, float) else int(v) for v in row[1:]])
    return buf.getvalue()
