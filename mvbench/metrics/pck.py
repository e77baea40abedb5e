"""Same-view 2D agreement: PCK@r against a reference model's keypoints."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Float, Int


def pck_counts(
    pred_xy: Float[np.ndarray, "*S joints c"],
    ref: Float[np.ndarray, "*S joints 3"],
    radii_px: Float[np.ndarray, " radii"] | Sequence[float],
    conf_gate: float = 0.3,
) -> tuple[Int[np.ndarray, "radii joints"], Int[np.ndarray, " joints"]]:
    """Per-keypoint PCK counts for several radii at once, pooled over the leading axes.

    Args:
        pred_xy: ``[..., J, ≥2]`` predicted pixels (extra channels ignored).
        ref: ``[..., J, 3]`` reference x px, y px, confidence (same camera and frames).
        radii_px: ``[R]`` hit radii, px (a hit is distance ≤ radius).
        conf_gate: a reference keypoint counts when its confidence ≥ gate and its coordinates are
            finite.

    Returns:
        ``(hits [R, J], counted [J])`` int64: counted reference keypoints and, per radius, those
        the prediction hits (a NaN prediction is a miss).
    """
    pred = np.asarray(pred_xy, dtype=np.float64)[..., :2]
    ref = np.asarray(ref, dtype=np.float64)
    if pred.shape[:-1] != ref.shape[:-1]:
        raise ValueError(f"pred {pred.shape} and ref {ref.shape} differ in leading shape")
    J = ref.shape[-2]
    with np.errstate(invalid="ignore"):
        counted = np.isfinite(ref[..., :2]).all(axis=-1) & (ref[..., 2] >= conf_gate)
        dist = np.sqrt(np.sum((pred - ref[..., :2]) ** 2, axis=-1))
    dist = np.where(counted, dist, np.nan).reshape(-1, J)  # NaN ≤ r is False: uncounted and NaN never hit
    hits = np.stack([np.count_nonzero(dist <= r, axis=0) for r in np.atleast_1d(radii_px)]).astype(np.int64)
    return hits, np.count_nonzero(counted.reshape(-1, J), axis=0).astype(np.int64)


def pck_counts_paired(
    pred: Float[np.ndarray, "*S jp c"],
    src: Int[np.ndarray, " k"],
    ref: Float[np.ndarray, "*S jr 3"],
    dst: Int[np.ndarray, " k"],
    radii_px: Float[np.ndarray, " radii"] | Sequence[float],
    conf_gate: float = 0.3,
) -> tuple[Int[np.ndarray, "radii k"], Int[np.ndarray, " k"]]:
    """:func:`pck_counts` of ``pred[..., src, :]`` against ``ref[..., dst, :]`` (the paired columns
    of two layouts) in one compiled pass that reads both in place (no gathered or widened copies);
    the same counts, the distances computed in float64 as there.

    Args:
        pred: ``[..., Jp, ≥2]`` predicted pixels (float32 or float64).
        src, dst: ``[K]`` the paired columns of ``pred`` and ``ref``.
        ref: ``[..., Jr, 3]`` reference x px, y px, confidence (same leading shape).
        radii_px, conf_gate: as :func:`pck_counts`.

    Returns:
        ``(hits [R, K], counted [K])`` int64.
    """
    from mvbench.metrics.reprojection import counts_kernels

    pred, ref = _float(pred), _float(ref)
    src = np.ascontiguousarray(src, dtype=np.int64)
    dst = np.ascontiguousarray(dst, dtype=np.int64)
    if (
        pred.shape[:-2] != ref.shape[:-2]
        or src.shape != dst.shape
        or pred.shape[-1] < 2
        or ref.shape[-1] != 3
    ):
        raise ValueError(
            f"pred {pred.shape} and ref {ref.shape} (paired columns {src.shape}, {dst.shape}) do not match"
        )
    if src.size and (
        src.min() < 0 or src.max() >= pred.shape[-2] or dst.min() < 0 or dst.max() >= ref.shape[-2]
    ):
        raise ValueError("paired columns outside pred's or ref's joints")
    radii = np.ascontiguousarray(np.atleast_1d(radii_px), dtype=np.float64)
    hits = np.zeros((radii.size, src.size), dtype=np.int64)
    counted = np.zeros(src.size, dtype=np.int64)
    counts_kernels().pck_hits(
        pred.reshape((-1,) + pred.shape[-2:]),
        src,
        ref.reshape((-1,) + ref.shape[-2:]),
        dst,
        radii,
        float(conf_gate),
        hits,
        counted,
    )
    return hits, counted


def _float(a) -> np.ndarray:
    a = np.asarray(a)
    return np.ascontiguousarray(a if a.dtype in (np.float32, np.float64) else a.astype(np.float64))


def pck(
    pred_xy: Float[np.ndarray, "*S joints c"],
    ref: Float[np.ndarray, "*S joints 3"],
    radius_px: float,
    conf_gate: float = 0.3,
    joints: Int[np.ndarray, " k"] | None = None,
) -> tuple[float, int]:
    """Fraction of reference keypoints that the prediction hits within ``radius_px``.

    Args:
        pred_xy: ``[..., J, ≥2]`` predicted pixels (extra channels, e.g. confidence, ignored).
        ref: ``[..., J, 3]`` reference x px, y px, confidence (same camera and frames).
        radius_px: hit radius, px (a hit is distance ≤ radius).
        conf_gate: a reference keypoint counts when its confidence ≥ gate and its coordinates are
            finite.
        joints: optional index array / group selecting keypoints along J (e.g. body 0–69).

    Returns:
        ``(fraction, n)`` with n the number of counted reference keypoints; a NaN prediction is a
        miss; ``(nan, 0)`` when nothing counts.
    """
    pred = np.asarray(pred_xy)
    ref = np.asarray(ref)
    if pred.shape[:-1] != ref.shape[:-1]:
        raise ValueError(f"pred {pred.shape} and ref {ref.shape} differ in leading shape")
    if joints is not None:
        idx = np.asarray(joints)
        pred, ref = pred[..., idx, :], ref[..., idx, :]
    hits, counted = pck_counts(pred, ref, [radius_px], conf_gate)
    n = int(counted.sum())
    return (float(hits[0].sum() / n) if n else float("nan")), n
