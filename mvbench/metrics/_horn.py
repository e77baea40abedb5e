"""The compiled closed-form Procrustes fit of :mod:`mvbench.metrics.procrustes` (Horn's quaternion
method: the rotation is the top eigenvector of a 4×4 built from the cross-covariance, always a
proper rotation), with the mean aligned error, one pass over a batch. Imported on first use (numba
is not loaded by ``import mvbench.metrics``); cached on disk, recompiled when this file or
:mod:`mvbench._eig4` changes."""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench._eig4 import jacobi_min_eigvec4


@nb.njit(cache=True, nogil=True)
def fit(src, dst, ok, scale, R, t, err):
    B, N = ok.shape
    M = np.empty((3, 3))
    A = np.empty((4, 4))
    V = np.empty((4, 4))
    ms = np.empty(3)
    md = np.empty(3)
    for b in range(B):
        n = 0
        ms[:] = 0.0
        md[:] = 0.0
        for i in range(N):
            if ok[b, i]:
                n += 1
                for a in range(3):
                    ms[a] += src[b, i, a]
                    md[a] += dst[b, i, a]
        var = 0.0
        M[:] = 0.0
        if n > 0:
            for a in range(3):
                ms[a] /= n
                md[a] /= n
            for i in range(N):
                if ok[b, i]:
                    for a in range(3):
                        xa = src[b, i, a] - ms[a]
                        var += xa * xa
                        for c in range(3):
                            M[a, c] += xa * (dst[b, i, c] - md[c])  # Σ src_a · dst_c
            var /= n
            for a in range(3):
                for c in range(3):
                    M[a, c] /= n
        finite = True
        for a in range(3):
            for c in range(3):
                finite &= np.isfinite(M[a, c])
        if n < 3 or not var > 0.0 or not finite:
            scale[b] = np.nan
            R[b] = np.nan
            t[b] = np.nan
            err[b] = np.nan
            continue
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
        Rb = R[b]
        Rb[0, 0], Rb[0, 1], Rb[0, 2] = w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)
        Rb[1, 0], Rb[1, 1], Rb[1, 2] = 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)
        Rb[2, 0], Rb[2, 1], Rb[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z
        sc = lam / var
        scale[b] = sc
        for a in range(3):
            t[b, a] = md[a] - sc * (Rb[a, 0] * ms[0] + Rb[a, 1] * ms[1] + Rb[a, 2] * ms[2])
        total = 0.0
        for i in range(N):
            if ok[b, i]:
                d2 = 0.0
                for a in range(3):
                    v = sc * (Rb[a, 0] * src[b, i, 0] + Rb[a, 1] * src[b, i, 1] + Rb[a, 2] * src[b, i, 2]) + t[b, a]
                    d2 += (v - dst[b, i, a]) ** 2
                total += np.sqrt(d2)
        err[b] = total / n
