"""Similarity (Umeyama) alignment and PA-MPJPE (DESIGN §6), batched over frames."""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Float


def umeyama(src: Float[np.ndarray, "*batch n 3"], dst: Float[np.ndarray, "*batch n 3"],
            valid: Bool[np.ndarray, "*batch n"] | None = None,
            ) -> tuple[Float[np.ndarray, "*batch"], Float[np.ndarray, "*batch 3 3"], Float[np.ndarray, "*batch 3"]]:
    """Least-squares similarity ``dst ≈ s·R·src + t`` (Umeyama 1991), batched.

    Args:
        src: ``[..., N, 3]`` points to move.
        dst: ``[..., N, 3]`` target points.
        valid: optional ``[..., N]`` bool; only these correspondences enter the fit. Invalid or
            non-finite entries are ignored.

    Returns:
        ``(scale [...], R [..., 3, 3], t [..., 3])`` with ``det R = +1`` (reflection-corrected) and
        ``t = μ_dst − s·R·μ_src``. Batches with fewer than 3 valid points or a degenerate source get
        NaN.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    ok = np.isfinite(src).all(-1) & np.isfinite(dst).all(-1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    m = ok[..., None].astype(np.float64)
    n = m.sum(axis=-2)  # [..., 1]
    s0, d0 = np.where(ok[..., None], src, 0.0), np.where(ok[..., None], dst, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu_s = s0.sum(-2) / n
        mu_d = d0.sum(-2) / n
        xs = (s0 - mu_s[..., None, :]) * m
        xd = (d0 - mu_d[..., None, :]) * m
        var_s = np.sum(xs * xs, axis=(-2, -1)) / n[..., 0]
        cov = np.einsum("...ni,...nj->...ij", xd, xs) / n[..., None]
    bad = (n[..., 0] < 3) | ~(var_s > 0) | ~np.isfinite(cov).all((-2, -1))
    cov = np.where(bad[..., None, None], np.eye(3), cov)
    U, D, Vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    sign = np.where(sign == 0, 1.0, sign)
    S = np.ones(D.shape)
    S[..., 2] = sign
    R = np.einsum("...ij,...j,...jk->...ik", U, S, Vt)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.sum(D * S, axis=-1) / var_s
    t = mu_d - scale[..., None] * np.einsum("...ij,...j->...i", R, mu_s)
    scale = np.where(bad, np.nan, scale)
    R = np.where(bad[..., None, None], np.nan, R)
    t = np.where(bad[..., None], np.nan, t)
    return scale, R, t


def pa_mpjpe(pred: Float[np.ndarray, "frames joints 3"], ref: Float[np.ndarray, "frames joints 3"],
             min_joints: int = 4) -> tuple[Float[np.ndarray, " frames"], int]:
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
    ok = np.isfinite(pred).all(-1) & np.isfinite(ref).all(-1)
    keep = ok.sum(-1) >= max(min_joints, 3)
    s, R, t = umeyama(pred, ref, ok)
    aligned = s[:, None, None] * np.einsum("fij,fnj->fni", R, pred) + t[:, None, :]
    with np.errstate(invalid="ignore"):
        d = np.where(ok, np.sqrt(np.sum((aligned - ref) ** 2, axis=-1)), 0.0)
        err = d.sum(-1) / ok.sum(-1)
    err = np.where(keep & np.isfinite(err), err, np.nan)
    return err, int(np.sum(np.isnan(err)))
