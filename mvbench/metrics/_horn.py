"""The compiled closed-form Procrustes fit of :mod:`mvbench.metrics.procrustes` (Horn's quaternion
method: the rotation is the top eigenvector of a 4×4 built from the cross-covariance, always a
proper rotation), with the mean aligned error, one pass over a batch. Imported on first use (numba
is not loaded by ``import mvbench.metrics``); cached on disk, recompiled when this file or
:mod:`mvbench._eig4` changes.

:func:`fit` fits given batches; :func:`pa_frames` is PA-MPJPE's scoring pass straight from a
model's 3D output and the reference (the joints gathered, the finite pairs found and the frames
classified in the same sweep, no intermediate arrays). Both run the one per-frame fit
:func:`_fit_one`, so they agree bit for bit.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench._eig4 import jacobi_min_eigvec4
from mvbench._numba import PYTHON_ERRORS


@nb.njit(**PYTHON_ERRORS)
def _fit_one(src, dst, ok, M, A, V, ms, md, Rb, tb):
    """The fit of one batch ``src, dst [N, 3]`` float64 over the pairs ``ok [N]``: writes ``Rb``,
    ``tb`` and returns ``(scale, mean aligned error)``; ``(nan, nan)`` (``Rb``, ``tb`` NaN) when
    fewer than 3 pairs, a degenerate source or a non-finite cross-covariance. ``M, A, V, ms, md``:
    scratch."""
    N = ok.shape[0]
    n = 0
    ms[:] = 0.0
    md[:] = 0.0
    for i in range(N):
        if ok[i]:
            n += 1
            for a in range(3):
                ms[a] += src[i, a]
                md[a] += dst[i, a]
    var = 0.0
    M[:] = 0.0
    if n > 0:
        for a in range(3):
            ms[a] /= n
            md[a] /= n
        for i in range(N):
            if ok[i]:
                for a in range(3):
                    xa = src[i, a] - ms[a]
                    var += xa * xa
                    for c in range(3):
                        M[a, c] += xa * (dst[i, c] - md[c])  # Σ src_a · dst_c
        var /= n
        for a in range(3):
            for c in range(3):
                M[a, c] /= n
    finite = True
    for a in range(3):
        for c in range(3):
            finite &= np.isfinite(M[a, c])
    if n < 3 or not var > 0.0 or not finite:
        Rb[:] = np.nan
        tb[:] = np.nan
        return np.nan, np.nan
    sxx, sxy, sxz = M[0, 0], M[0, 1], M[0, 2]
    syx, syy, syz = M[1, 0], M[1, 1], M[1, 2]
    szx, szy, szz = M[2, 0], M[2, 1], M[2, 2]
    A[0, 0], A[1, 1], A[2, 2], A[3, 3] = sxx + syy + szz, sxx - syy - szz, -sxx + syy - szz, -sxx - syy + szz
    A[0, 1] = A[1, 0] = syz - szy
    A[0, 2] = A[2, 0] = szx - sxz
    A[0, 3] = A[3, 0] = sxy - syx
    A[1, 2] = A[2, 1] = sxy + syx
    A[1, 3] = A[3, 1] = szx + sxz
    A[2, 3] = A[3, 2] = syz + szy
    # the largest eigenvalue of the symmetric A and its unit vector q: the smallest of −A
    for i in range(4):
        for j in range(4):
            A[i, j] = -A[i, j]
    best = jacobi_min_eigvec4(A, V)
    lam = -A[best, best]
    nq = np.sqrt(V[0, best] ** 2 + V[1, best] ** 2 + V[2, best] ** 2 + V[3, best] ** 2)
    w, x, y, z = V[0, best] / nq, V[1, best] / nq, V[2, best] / nq, V[3, best] / nq
    Rb[0, 0], Rb[0, 1], Rb[0, 2] = w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)
    Rb[1, 0], Rb[1, 1], Rb[1, 2] = 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)
    Rb[2, 0], Rb[2, 1], Rb[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z
    sc = lam / var
    for a in range(3):
        tb[a] = md[a] - sc * (Rb[a, 0] * ms[0] + Rb[a, 1] * ms[1] + Rb[a, 2] * ms[2])
    total = 0.0
    for i in range(N):
        if ok[i]:
            d2 = 0.0
            for a in range(3):
                v = sc * (Rb[a, 0] * src[i, 0] + Rb[a, 1] * src[i, 1] + Rb[a, 2] * src[i, 2]) + tb[a]
                d2 += (v - dst[i, a]) ** 2
            total += np.sqrt(d2)
    return sc, total / n


@nb.njit(**PYTHON_ERRORS)
def fit(src, dst, ok, scale, R, t, err):
    """Every batch ``b`` of ``src, dst [B, N, 3]`` over ``ok [B, N]``: ``scale [B]``, ``R [B, 3, 3]``,
    ``t [B, 3]``, ``err [B]`` (NaN where the fit has no answer)."""
    M = np.empty((3, 3))
    A = np.empty((4, 4))
    V = np.empty((4, 4))
    ms = np.empty(3)
    md = np.empty(3)
    for b in range(ok.shape[0]):
        scale[b], err[b] = _fit_one(src[b], dst[b], ok[b], M, A, V, ms, md, R[b], t[b])


SKIPPED, SCORED = 1, 2  # pa_frames' status codes (0: the model has no 3D at any of the joints)


@nb.njit(**PYTHON_ERRORS)
def pa_frames(pred, joints, ref, min_joints, err, status):
    """PA-MPJPE per frame of ``pred[:, joints]`` against ``ref``.

    ``pred [F, Jm, 3]`` float32 (the model's 3D, its whole layout), ``joints [J]`` the columns
    scored, ``ref [F, J, 3]`` float64 (NaN: not triangulated). A joint enters where both are finite.
    ``status [F]``: 0 where no scored joint of the prediction is finite (nothing to score), ``SKIPPED``
    where fewer than ``max(min_joints, 3)`` pairs or no fit, else ``SCORED`` with ``err [F]`` the
    mean aligned error mm (NaN otherwise).
    """
    F, J = ref.shape[0], ref.shape[1]
    src = np.empty((J, 3))
    dst = np.empty((J, 3))
    ok = np.empty(J, dtype=np.bool_)
    M = np.empty((3, 3))
    A = np.empty((4, 4))
    V = np.empty((4, 4))
    ms = np.empty(3)
    md = np.empty(3)
    Rb = np.empty((3, 3))
    tb = np.empty(3)
    need = max(min_joints, 3)
    for f in range(F):
        has_pred = False
        n = 0
        for i in range(J):
            p_ok = True
            r_ok = True
            for a in range(3):
                v = np.float64(pred[f, joints[i], a])
                r = ref[f, i, a]
                src[i, a] = v
                dst[i, a] = r
                p_ok &= np.isfinite(v)
                r_ok &= np.isfinite(r)
            has_pred |= p_ok
            ok[i] = p_ok and r_ok
            n += ok[i]
        err[f] = np.nan
        if not has_pred:
            status[f] = 0
            continue
        status[f] = SKIPPED
        if n < need:
            continue
        _, e = _fit_one(src, dst, ok, M, A, V, ms, md, Rb, tb)
        if np.isfinite(e):
            err[f] = e
            status[f] = SCORED
