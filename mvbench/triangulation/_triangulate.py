"""``triangulate``: confidence-weighted DLT and the robust (published + refined) triangulation."""

from __future__ import annotations

import dataclasses

import numpy as np

from mvbench.triangulation._linear import NormalEquations, normal_equations, weighted_solve
from mvbench.triangulation._robust import refine_pixel, robust_weights

METHODS = ("robust", "dlt")
CHUNK = 4096  # points per block: the [pairs, points] working arrays then stay in cache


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


def prepare(rig, kp: np.ndarray, conf_gate: float) -> tuple[NormalEquations, np.ndarray, np.ndarray]:
    """Gate, undistort (full model) and build normal equations.

    Args:
        rig: :class:`mvbench.Rig` with C cameras.
        kp: ``[C, N, 3]`` x px, y px, confidence.
        conf_gate: detections with confidence < gate (or NaN coordinates/confidence) are unusable.

    Returns:
        ``(normal equations, px [C, N, 2], conf [C, N])``.
    """
    px, conf = kp[..., :2], kp[..., 2]
    with np.errstate(invalid="ignore"):
        usable = np.isfinite(px).all(axis=-1) & np.isfinite(conf) & (conf >= conf_gate)
    xy = rig.undistort(np.where(usable[..., None], px, np.nan))
    usable &= np.isfinite(xy).all(axis=-1)
    return normal_equations(xy, usable, rig.R, rig.t), px, conf


def _finish(parts, S: tuple, C: int) -> Triangulation:
    """Assemble chunk results ``[(ne, X [3, n] scaled, w [C, n]), ...]`` into a Triangulation."""
    if parts:
        usable = np.concatenate([ne.usable for ne, _, _ in parts], axis=1)
        pts = np.concatenate([ne.to_world(X) for ne, X, _ in parts], axis=0)
        w = np.concatenate([w for _, _, w in parts], axis=1)
    else:
        usable, pts, w = np.zeros((C, 0), bool), np.zeros((0, 3)), np.zeros((C, 0))
    n_cam = usable.sum(axis=0)
    bad = (n_cam < 2) | ~np.isfinite(pts).all(axis=-1)
    pts[bad] = np.nan
    w = np.where(usable & ~bad, w, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        conf3 = np.where(bad, np.nan, (w * w).sum(axis=0) / w.sum(axis=0))
    return Triangulation(
        points=pts.reshape(S + (3,)),
        weights=w.reshape((C,) + S),
        confidence=conf3.reshape(S),
        n_cameras=n_cam.astype(np.int64).reshape(S),
        n_failed=int(bad.sum()),
    )


def _projector(rig):
    """``[N, 3]`` world mm → ``[C, N, 2]`` distorted pixels, all cameras at once (the core's
    distortion model, batched over cameras)."""
    from mvbench.camera import distort_normalized

    R, t, K, dist = rig.R, rig.t, rig.K, rig.dist[:, None, :]

    def project(points_world):
        pc = np.einsum("cij,nj->cni", R, points_world) + t[:, None, :]
        xyd = distort_normalized(pc[..., :2] / pc[..., 2:3], dist)
        u = K[:, 0, 0, None] * xyd[..., 0] + K[:, 0, 1, None] * xyd[..., 1] + K[:, 0, 2, None]
        v = K[:, 1, 1, None] * xyd[..., 1] + K[:, 1, 2, None]
        return np.stack([u, v], axis=-1)

    return project


def triangulate(
    rig,
    keypoints,
    method: str = "robust",
    sigma_mm: float = 150.0,
    conf_gate: float = 0.5,
    refine: bool = True,
    sigma_px: float = 10.0,
    refine_iters: int = 3,
) -> Triangulation:
    """Triangulate 2D keypoints across a rig (DESIGN §6).

    Detections are undistorted with each camera's full OpenCV model first. A detection is
    *usable* when its coordinates and confidence are finite and its confidence is ≥ ``conf_gate``.
    Every DLT here is the inhomogeneous linear least squares on the weighted rows ``w·(x·P₃ − P₁)``,
    ``w·(y·P₃ − P₂)`` of ``P = [R | t]`` in normalised image coordinates (see
    :mod:`mvbench.triangulation._linear`), solved in closed form for all points at once.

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
        published method exactly.

    Args:
        rig: :class:`mvbench.Rig`; camera ``c`` of ``keypoints`` is ``rig.cameras[c]``.
        keypoints: ``[C, *S, 3]`` x px, y px, confidence (e.g. ``[C, T, J, 3]`` or ``[C, N, 3]``);
            NaN coordinates or confidence 0 mark a missing detection.
        method: ``"robust"`` or ``"dlt"``.
        sigma_mm: σ of the published pair weighting, mm.
        conf_gate: confidence gate.
        refine: run the pixel-space refinement (robust only).
        sigma_px: σ of the refinement, px.
        refine_iters: refinement rounds.

    Returns:
        :class:`Triangulation`; points with fewer than 2 usable cameras (or a singular system) are
        NaN and counted in ``n_failed`` — never an exception.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    kp = _as_points(rig, keypoints)
    S, kp = kp.shape[1:-1], kp.reshape(len(rig), -1, 3)
    project = _projector(rig)
    parts = []
    for s0 in range(0, kp.shape[1], CHUNK):  # chunks keep the working arrays in cache
        ne, px, conf = prepare(rig, kp[:, s0:s0 + CHUNK], conf_gate)
        if method == "dlt":
            w = np.where(ne.usable, conf, 0.0)
            X = weighted_solve(ne, w)
        else:
            w = robust_weights(ne, sigma_mm)
            X = weighted_solve(ne, w)
            if refine and refine_iters > 0:
                X, w = refine_pixel(ne, X, w, project, px, sigma_px, refine_iters)
        parts.append((ne, X, w))
    return _finish(parts, S, len(rig))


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
    S = kp.shape[1:-1]
    w = np.asarray(weights, dtype=np.float64).reshape(len(rig), -1)
    kp = kp.reshape(len(rig), -1, 3)
    kp[..., 2] = np.where(w > 0, 1.0, 0.0)
    parts = []
    for s0 in range(0, kp.shape[1], CHUNK):
        ne, _, _ = prepare(rig, kp[:, s0:s0 + CHUNK], conf_gate=0.5)
        parts.append((ne, weighted_solve(ne, w[:, s0:s0 + CHUNK]), w[:, s0:s0 + CHUNK]))
    return _finish(parts, S, len(rig))
