"""Similarity (Umeyama) alignment and PA-MPJPE, batched over frames.

The fit is Horn's closed form (1987): the rotation is the unit quaternion of the largest
eigenvalue of a 4 × 4 symmetric matrix built from the cross-covariance, found by cyclic Jacobi
rotations in one compiled pass per batch — a proper rotation by construction (the reflection case
of an SVD-based Umeyama fit needs no special step), with the scale ``λ_max / var_src`` and the
translation of Umeyama (1991). It agrees with the SVD form (the tests' reference) to rounding:
aligned points within ~1e-9 mm on body-sized inputs.
"""

from __future__ import annotations

import functools

import numpy as np
from jaxtyping import Bool, Float, Int


def _valid_pairs(src: np.ndarray, dst: np.ndarray, valid) -> np.ndarray:
    ok = np.isfinite(src).all(-1) & np.isfinite(dst).all(-1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    return ok


def umeyama(
    src: Float[np.ndarray, "*batch n 3"],
    dst: Float[np.ndarray, "*batch n 3"],
    valid: Bool[np.ndarray, "*batch n"] | None = None,
) -> tuple[Float[np.ndarray, "*batch"], Float[np.ndarray, "*batch 3 3"], Float[np.ndarray, "*batch 3"]]:
    """Least-squares similarity ``dst ≈ s·R·src + t`` (Umeyama 1991), batched.

    Args:
        src: ``[..., N, 3]`` points to move.
        dst: ``[..., N, 3]`` target points.
        valid: optional ``[..., N]`` bool; only these correspondences enter the fit. Invalid or
            non-finite entries are ignored.

    Returns:
        ``(scale [...], R [..., 3, 3], t [..., 3])`` with ``det R = +1`` (the best proper rotation)
        and ``t = μ_dst − s·R·μ_src``. Batches with fewer than 3 valid points or a degenerate
        source get NaN.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    ok = _valid_pairs(src, dst, valid)
    batch, n = ok.shape[:-1], ok.shape[-1]
    B = int(np.prod(batch))
    s = np.empty(B)
    R = np.empty((B, 3, 3))
    t = np.empty((B, 3))
    err = np.empty(B)
    if B:
        _kernels().fit(
            np.ascontiguousarray(src.reshape(B, n, 3)),
            np.ascontiguousarray(dst.reshape(B, n, 3)),
            np.ascontiguousarray(ok.reshape(B, n)),
            s,
            R,
            t,
            err,
        )
    return s.reshape(batch), R.reshape(batch + (3, 3)), t.reshape(batch + (3,))


@functools.cache
def _kernels():
    """:mod:`mvbench.metrics._horn`: the fit (and the mean aligned error) of every batch in one
    compiled pass, and PA-MPJPE's scoring pass; compiled on first use, cached on disk."""
    from pathlib import Path

    from mvbench import _eig4
    from mvbench.metrics import _horn
    from mvbench._numba_cache import refresh_if_sources_changed

    refresh_if_sources_changed([_horn, _eig4], Path(__file__).parent / "__pycache__" / "horn_sources.sha256")
    return _horn


def pa_mpjpe(
    pred: Float[np.ndarray, "frames joints 3"], ref: Float[np.ndarray, "frames joints 3"], min_joints: int = 4
) -> tuple[Float[np.ndarray, " frames"], int]:
    """Procrustes-aligned mean per-joint position error, per frame.

    Per frame, ``pred`` is aligned onto ``ref`` by :func:`umeyama` (with scale) over the joints
    whose pred and ref are both finite, then the mean Euclidean error over those joints is taken.
    Select the scored set (e.g. ``core11``) before calling.

    Args:
        pred: ``[F, J, 3]`` predicted 3D keypoints (any frame, e.g. camera frame), mm.
        ref: ``[F, J, 3]`` reference 3D keypoints (world), mm; NaN where not triangulated.
        min_joints: frames with fewer valid joints are skipped.

    Returns:
        ``(err_mm [F], n_skipped)``; skipped frames are NaN in ``err_mm``.
    """
    pred = np.asarray(pred, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if pred.shape != ref.shape or pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"pred {pred.shape} and ref {ref.shape} must both be [F, J, 3]")
    ok = _valid_pairs(pred, ref, None)
    F = pred.shape[0]
    s, R, t, err = np.empty(F), np.empty((F, 3, 3)), np.empty((F, 3)), np.empty(F)
    if F:
        _kernels().fit(np.ascontiguousarray(pred), np.ascontiguousarray(ref), ok, s, R, t, err)
    keep = ok.sum(-1) >= max(min_joints, 3)
    err = np.where(keep & np.isfinite(err), err, np.nan)
    return err, int(np.sum(np.isnan(err)))


PA_UNSCORED, PA_SKIPPED, PA_SCORED = 0, 1, 2  # pa_mpjpe_frames' status codes (mvbench.metrics._horn's)


def pa_mpjpe_frames(
    pred: Float[np.ndarray, "frames jm 3"],
    joints: Int[np.ndarray, " joints"],
    ref: Float[np.ndarray, "frames joints 3"],
    min_joints: int = 4,
) -> tuple[Float[np.ndarray, " frames"], Int[np.ndarray, " frames"]]:
    """:func:`pa_mpjpe` of ``pred[:, joints]`` against ``ref`` in one compiled pass over the frames,
    straight from a model's whole output (no gathered or widened copies), with each frame's status.

    Args:
        pred: ``[F, Jm, 3]`` float32 or float64 predicted 3D (the model's whole layout), mm.
        joints: ``[J]`` the columns of ``pred`` scored, in ``ref``'s order.
        ref: ``[F, J, 3]`` reference 3D, mm; NaN where not triangulated.
        min_joints: frames with fewer valid pairs are skipped.

    Returns:
        ``(err_mm [F], status [F] int8)``: status 0 where the prediction has no finite joint among
        ``joints`` (nothing to score), 1 skipped (too few pairs, or no fit), 2 scored; ``err_mm`` is
        :func:`pa_mpjpe`'s value where scored (bit for bit: the same compiled fit), else NaN.
    """
    pred = np.ascontiguousarray(pred)
    if pred.dtype not in (np.float32, np.float64):
        pred = pred.astype(np.float64)
    ref = np.ascontiguousarray(ref, dtype=np.float64)
    joints = np.ascontiguousarray(joints, dtype=np.int64)
    if (
        pred.ndim != 3
        or ref.ndim != 3
        or pred.shape[0] != ref.shape[0]
        or ref.shape[1:] != (joints.size, 3)
        or pred.shape[-1] != 3
    ):
        raise ValueError(
            f"pred {pred.shape}, joints ({joints.size},) and ref {ref.shape} must be "
            f"[F, Jm, 3], [J], [F, J, 3]"
        )
    if joints.size and (joints.min() < 0 or joints.max() >= pred.shape[1]):
        raise ValueError(f"joints outside pred's {pred.shape[1]} columns")
    F = ref.shape[0]
    err, status = np.empty(F), np.empty(F, dtype=np.int8)
    if F:
        _kernels().pa_frames(pred, joints, ref, int(min_joints), err, status)
    return err, status
