"""``triangulate``: confidence-weighted DLT and the robust (published + refined) triangulation.

The numerics run in compiled, point-parallel numba kernels (:mod:`mvbench.triangulation._kernels`),
imported on first use so ``import mvbench`` does not load numba; this module validates the input,
builds the rig's scaled frame and reshapes the results.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np

_LOCK = threading.Lock()

METHODS = ("robust", "dlt")


@dataclasses.dataclass
class Triangulation:
    """A triangulated point set.

    Attributes:
        points: ``[*S, 3]`` float64 world points, mm; NaN where fewer than 2 cameras were usable.
        weights: ``[C, *S]`` final per-camera weights (0 for unusable detections).
        confidence: ``[*S]`` 3D confidence Σw²/Σw over cameras (NaN where the point is NaN).
        n_cameras: ``[*S]`` int, number of usable detections (finite and kept by the gate).
        n_failed: number of NaN points.
    """

    points: np.ndarray
    weights: np.ndarray
    confidence: np.ndarray
    n_cameras: np.ndarray
    n_failed: int


def _as_points(rig, keypoints) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=np.float64)
    C = len(rig)
    if kp.ndim < 2 or kp.shape[0] != C or kp.shape[-1] != 3:
        raise ValueError(f"keypoints must be [C={C}, ..., 3], got {kp.shape}")
    return kp


def _run(rig, kp: np.ndarray, wts: np.ndarray | None, gate: float, robust: bool, sigma_mm: float = 150.0,
         sigma_px: float = 10.0, refine_iters: int = 0) -> Triangulation:
    """Run the compiled kernel on ``kp [C, *S, 3]`` and assemble the :class:`Triangulation`.

    A detection is usable where its coordinates and confidence (channel 2) are finite, the
    confidence is ≥ ``gate`` and its undistortion is finite. ``wts [C, *S]``: the weights of the
    weighted DLT when not ``robust`` (None: the confidences).
    """
    import numba

    from mvbench.triangulation._kernels import MODE_ROBUST, MODE_WEIGHTED, triangulate_points
    from mvbench.triangulation._linear import scaled_frame

    C, S = len(rig), kp.shape[1:-1]
    kp = np.ascontiguousarray(kp.reshape(C, -1, 3))
    N = kp.shape[1]
    R, t = rig.R.reshape(C, 3, 3), rig.t.reshape(C, 3)
    center, scale, ts = scaled_frame(R, t)
    # every element is written by the kernel (NaN / 0 where a point fails), so no fill here
    pts = np.empty((N, 3))
    w = np.empty((C, N))
    n_cam = np.empty(N, dtype=np.int64)
    conf3 = np.empty(N)
    if N and C:
        if robust or wts is None:
            wts = np.empty((C, 0))  # robust: unused; weighted DLT: the confidences kp[..., 2]
        else:
            wts = np.ascontiguousarray(wts, dtype=np.float64).reshape(C, N)
        # one parallel kernel at a time per process (numba's thread pool is shared); tasks are
        # handed out two at a time (dynamic), so a thread descheduled on a busy machine does not
        # hold back the others as static partitioning would
        with _LOCK, numba.parallel_chunksize(2):
            triangulate_points(kp, wts, float(gate), MODE_ROBUST if robust else MODE_WEIGHTED,
                               np.ascontiguousarray(rig.K.reshape(C, 3, 3)), np.ascontiguousarray(rig.dist.reshape(C, 8)),
                               np.ascontiguousarray(R), np.ascontiguousarray(ts), center, scale, float(sigma_mm),
                               float(sigma_px), int(refine_iters), pts, w, n_cam, conf3)
    else:
        pts[:] = np.nan
        w[:] = 0.0
        n_cam[:] = 0
        conf3[:] = np.nan
    return Triangulation(
        points=pts.reshape(S + (3,)),
        weights=w.reshape((C,) + S),
        confidence=conf3.reshape(S),
        n_cameras=n_cam.reshape(S),
        n_failed=int(np.count_nonzero(np.isnan(pts[:, 0]))),
    )


def triangulate(
    rig,
    keypoints,
    method: str = "robust",
    sigma_mm: float = 150.0,
    conf_gate: float = 0.5,
    refine: bool = True,
    sigma_px: float = 10.0,
    refine_iters: int = 2,
) -> Triangulation:
    """Triangulate 2D keypoints across a rig (DESIGN §6).

    Detections are undistorted with each camera's full OpenCV model first. A detection is
    *usable* when its coordinates and confidence are finite and its confidence is ≥ ``conf_gate``.
    Every DLT here is the inhomogeneous linear least squares on the weighted rows ``w·(x·P₃ − P₁)``,
    ``w·(y·P₃ − P₂)`` of ``P = [R | t]`` in normalised image coordinates (see
    :mod:`mvbench.triangulation._linear`), solved in closed form per point by compiled kernels
    (:mod:`mvbench.triangulation._kernels`, numba, parallel over points).

    Methods:
        ``"dlt"``: weighted DLT over the usable detections with weight = confidence (rows scaled by
        the confidence, so the normal matrix carries confidence²); detections below the gate are
        removed, not down-weighted.
        ``"robust"``: the published method — confidences binarised at the gate, every camera pair
        triangulated, Weiszfeld geometric median of the pair points (≤ 100 iterations, 1e-2 mm),
        per-camera weight = median over its pairs of ``exp(−e²/σ²)`` (``e`` mm from the median,
        σ = ``sigma_mm``), final weighted DLT. With ``refine=True`` (default) the detections are
        then re-weighted ``refine_iters`` times by ``exp(−e_px²/σ_px²)`` of their reprojection
        error in pixels (through the full distortion model) and re-solved; ``refine=False`` is the
        published method (it agrees with a straightforward per-point float64 implementation to
        ~0.02 mm; the kernels reach the same median with over-relaxed float32 Weiszfeld steps).

    Args:
        rig: :class:`mvbench.Rig`; camera ``c`` of ``keypoints`` is ``rig.cameras[c]``.
        keypoints: ``[C, *S, 3]`` x px, y px, confidence (e.g. ``[C, T, J, 3]`` or ``[C, N, 3]``);
            NaN coordinates or confidence 0 mark a missing detection.
        method: ``"robust"`` or ``"dlt"``.
        sigma_mm: σ of the published pair weighting, mm.
        conf_gate: confidence gate.
        refine: run the pixel-space refinement (robust only).
        sigma_px: σ of the refinement, px.
        refine_iters: refinement rounds (2: on the benchmark's data a third round changes the mean
            3D error by < 1e-4 mm; 1 leaves it 0.5 % higher with 5 % gross outliers).

    Returns:
        :class:`Triangulation`; points with fewer than 2 usable cameras (or a singular system) are
        NaN and counted in ``n_failed`` — never an exception.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    kp = _as_points(rig, keypoints)
    if method == "dlt":
        return _run(rig, kp, None, conf_gate, robust=False)
    return _run(rig, kp, None, conf_gate, robust=True, sigma_mm=sigma_mm, sigma_px=sigma_px,
                refine_iters=refine_iters if refine else 0)


def triangulate_weighted(rig, keypoints, weights) -> Triangulation:
    """Weighted DLT with caller-given weights (e.g. an oracle that zeroes known outliers).

    Args:
        rig: :class:`mvbench.Rig`.
        keypoints: ``[C, *S, 3]``; the confidence channel is ignored except that NaN coordinates
            make a detection unusable.
        weights: ``[C, *S]`` non-negative; 0 removes a detection.

    Returns:
        :class:`Triangulation` (``n_cameras`` counts detections with weight > 0).
    """
    kp = _as_points(rig, keypoints).copy()
    w = np.asarray(weights, dtype=np.float64).reshape(kp.shape[:-1])
    kp[..., 2] = np.where(w > 0, 1.0, 0.0)
    return _run(rig, kp, w, gate=0.5, robust=False)
