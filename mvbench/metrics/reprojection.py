"""Reprojection error of a triangulated reconstruction, pure array functions."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Bool, Float

if TYPE_CHECKING:
    from mvbench.camera import Rig


def reprojection_errors(
    rig: Rig, points_world: Float[np.ndarray, "*S 3"], keypoints: Float[np.ndarray, "cams *S c"]
) -> Float[np.ndarray, "cams *S"]:  # noqa: F821 (a jaxtyping shape)
    """Distance between each detection and its 3D point reprojected through that camera.

    The projection includes each camera's full distortion model.

    Args:
        rig: :class:`mvbench.Rig` with C cameras.
        points_world: ``[*S, 3]`` world points, mm (e.g. ``[T, J, 3]``); NaN for missing points.
        keypoints: ``[C, *S, ≥2]`` detections (x px, y px, …) in the rig's camera order.

    Returns:
        ``[C, *S]`` errors in px; NaN where the 3D point or the detection is NaN.
    """
    pts = np.asarray(points_world, dtype=np.float64)
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape[0] != len(rig) or kp.shape[1:-1] != pts.shape[:-1]:
        raise ValueError(
            f"keypoints {kp.shape} do not match rig of {len(rig)} cameras and points {pts.shape}"
        )
    proj = rig.project(pts)
    return np.sqrt(np.sum((proj - kp[..., :2]) ** 2, axis=-1))


@functools.cache
def counts_kernels():
    """:mod:`mvbench.metrics._counts` (compiled passes of the per-recording scores), imported on first
    use after its numba cache is refreshed if it or :mod:`mvbench.lens` changed."""
    from mvbench import lens
    from mvbench.metrics import _counts
    from mvbench._numba_cache import refresh_if_sources_changed

    refresh_if_sources_changed(
        [_counts, lens], Path(__file__).parent / "__pycache__" / "counts_sources.sha256"
    )
    return _counts


def rig_to_camera(rig: Rig, points_world: Float[np.ndarray, "*S 3"]) -> Float[np.ndarray, "cams *S 3"]:
    """``rig.world_to_camera(points_world)``: ``[*S, 3]`` world mm → ``[C, *S, 3]`` camera frames mm,
    compiled (:func:`mvbench.metrics._counts.to_camera`, ~8× faster on a recording's points) for a
    rig of two or more cameras with C-contiguous rotations and float32 or C-contiguous float64
    points, else numpy's own. The compiled pass sums each coordinate in the order numpy's einsum
    uses on contiguous float64 input: the same values where a numpy build sums that way, the same
    to rounding where it does not. NaN points give NaN."""
    pts = np.asarray(points_world)
    # numpy widens float32 into a contiguous copy; float64 it reads in place, and strided input (or
    # a strided rotation) may take another einsum loop: then numpy's own
    if (
        len(rig) < 2
        or not (pts.dtype == np.float32 or (pts.dtype == np.float64 and pts.flags.c_contiguous))
        or not all(c.R.flags.c_contiguous for c in rig.cameras)
    ):
        return rig.world_to_camera(points_world)
    C, S = len(rig), pts.shape[:-1]
    out = np.empty((C,) + S + (3,))
    counts_kernels().to_camera(
        np.ascontiguousarray(pts).reshape(-1, 3),
        np.ascontiguousarray(rig.R, dtype=np.float64),
        np.ascontiguousarray(rig.t, dtype=np.float64),
        out.reshape(C, -1, 3),
    )
    return out


def project_camera_points(
    rig: Rig, points_cam: Float[np.ndarray, "cams *S 3"]
) -> Float[np.ndarray, "cams *S 2"]:
    """Each camera's camera-frame points (``rig.world_to_camera`` of world points, ``[C, *S, 3]`` mm)
    → ``[C, *S, 2]`` distorted pixels: the same values as ``rig.project`` of the world points (the
    same functions on the same camera-frame coordinates), for callers that need those too."""
    from mvbench.lens import pad_dist, project_camera_frame

    pc = np.asarray(points_cam, dtype=np.float64)
    if pc.shape[0] != len(rig) or pc.shape[-1] != 3:
        raise ValueError(f"points_cam {pc.shape} do not match rig of {len(rig)} cameras")
    out = np.empty(pc.shape[:-1] + (2,))
    for i, c in enumerate(rig.cameras):
        if c.fisheye:  # numpy's own sqrt / arctan, as Camera.project
            out[i] = project_camera_frame(pc[i], c.K, c.dist, fisheye=True)
        else:  # the pinhole model compiled from the same functions: the same values, ~4× faster
            counts_kernels().project_pinhole(
                np.ascontiguousarray(pc[i]).reshape(-1, 3),
                np.asarray(c.K, dtype=np.float64),
                np.ascontiguousarray(pad_dist(c.dist), dtype=np.float64),
                out[i].reshape(-1, 2),
            )
    return out


def _gated(err_px, conf, gate):
    err = np.asarray(err_px, dtype=np.float64)
    conf = np.asarray(conf, dtype=np.float64)
    if err.shape != conf.shape:
        raise ValueError(f"err_px {err.shape} and conf {conf.shape} differ in shape")
    with np.errstate(invalid="ignore"):
        return err, conf > gate


def mean_reprojection(
    err_px: Float[np.ndarray, "*S"], conf: Float[np.ndarray, "*S"], gate: float = 0.5
) -> tuple[float, int]:
    """Mean reprojection error over the detections with confidence > ``gate``.

    Args:
        err_px: ``[...]`` errors, px (from :func:`reprojection_errors`).
        conf: ``[...]`` detection confidences, same shape.
        gate: strict confidence gate.

    Returns:
        ``(mean px, n)`` over gated detections whose error is finite (a NaN 3D point is left out
        here; :func:`gc` counts it as a miss). ``(nan, 0)`` when there are none.
    """
    err, keep = _gated(err_px, conf, gate)
    sel = err[keep & np.isfinite(err)]
    return (float(sel.mean()) if sel.size else float("nan")), int(sel.size)


def gc(
    err_px: Float[np.ndarray, "*S"],
    conf: Float[np.ndarray, "*S"],
    d: float,
    gate: float = 0.5,
    detected: Bool[np.ndarray, "*S"] | None = None,
) -> tuple[float, int]:
    """Geometric consistency GC_d: fraction of gated detections reprojecting within ``d`` px.

    Args:
        err_px: ``[...]`` reprojection errors, px; NaN where the 3D point is missing (a miss) or
            the detection itself is missing.
        conf: ``[...]`` confidences; a detection counts when ``conf > gate``.
        d: threshold, px (strict: ``err < d``).
        gate: confidence gate.
        detected: optional ``[...]`` bool, whether the 2D detection is finite. Without it a
            detection is taken as present wherever its confidence passes the gate, so a NaN error
            there is a miss (pass ``np.isfinite(keypoints[..., :2]).all(-1)`` to drop NaN 2D).

    Returns:
        ``(fraction, n)`` with n the number of gated detections; ``(nan, 0)`` when none.
    """
    err, keep = _gated(err_px, conf, gate)
    if detected is not None:
        keep &= np.asarray(detected, dtype=bool)
    n = int(keep.sum())
    if n == 0:
        return float("nan"), 0
    with np.errstate(invalid="ignore"):
        hit = keep & (err < d)  # NaN < d is False: a missing 3D point is a miss
    return float(hit.sum() / n), n
