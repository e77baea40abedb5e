"""The exact fallback of the DLT: the smallest eigenvector of a symmetric 4×4 by cyclic Jacobi
(no allocation, no LAPACK call), for the few systems whose Newton steps do not settle."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench.triangulation._kernels._common import OPT


@nb.njit(**OPT)
def jacobi_min_eigvec4(M, V):
    """Cyclic Jacobi on the symmetric 4×4 ``M`` (destroyed): ``V`` gets the eigenvectors (columns);
    returns the column of the smallest eigenvalue. Rotations until the off-diagonal mass is
    < 1e-30 of the total (≤ 15 sweeps; a 4×4 takes ~5). No allocation, no LAPACK call: this is
    the fallback of :func:`mvbench.triangulation._kernels._solve.homogeneous`, called for a few % of two-view systems."""
    for a in range(4):
        for b in range(4):
            V[a, b] = 1.0 if a == b else 0.0
    for _ in range(15):
        off = 0.0
        tot = 0.0
        for a in range(4):
            tot += M[a, a] * M[a, a]
            for b in range(a + 1, 4):
                off += M[a, b] * M[a, b]
        if off <= 1e-30 * (tot + off):
            break
        for p in range(3):
            for q in range(p + 1, 4):
                apq = M[p, q]
                if apq == 0.0:
                    continue
                theta = (M[q, q] - M[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for k in range(4):  # M ← Jᵀ M J
                    mkp, mkq = M[k, p], M[k, q]
                    M[k, p] = c * mkp - sn * mkq
                    M[k, q] = sn * mkp + c * mkq
                for k in range(4):
                    mpk, mqk = M[p, k], M[q, k]
                    M[p, k] = c * mpk - sn * mqk
                    M[q, k] = sn * mpk + c * mqk
                for k in range(4):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p] = c * vkp - sn * vkq
                    V[k, q] = sn * vkp + c * vkq
    best = 0
    for a in range(1, 4):
        best = a if M[a, a] < M[best, best] else best
    return best


@nb.njit(**OPT)
def homogeneous_exact(h, fr, M, V):
    """The homogeneous DLT by a symmetric eigensolver (:func:`jacobi_min_eigvec4`) of the
    world-frame 4×4 matrix ``T⁻ᵀ M' T⁻¹`` (``M'`` the scaled-frame one, ``T = [[sI, c], [0, 1]]``),
    normalised by its largest diagonal entry; returns the scaled-frame point (NaN where the
    eigenvector's last entry is 0). Scratch ``M, V [4, 4]``. The rare fallback of
    :func:`mvbench.triangulation._kernels._solve.homogeneous` (``h``, ``fr``: its system and frame)."""
    A, B, Cc, D, E, F, g0, g1, g2, q0 = h
    c0, c1, c2, s = fr
    # T⁻¹ = [[I/s, −c/s], [0, 1]]:  Mw = T⁻ᵀ M' T⁻¹, with M' = [[H, −g], [−gᵀ, q0]]
    H00, H01, H02, H11, H12, H22 = A / (s * s), B / (s * s), Cc / (s * s), D / (s * s), E / (s * s), F / (s * s)
    h0 = -(A * c0 + B * c1 + Cc * c2) / (s * s) - g0 / s  # Mw[i, 3]
    h1 = -(B * c0 + D * c1 + E * c2) / (s * s) - g1 / s
    h2 = -(Cc * c0 + E * c1 + F * c2) / (s * s) - g2 / s
    cHc = (c0 * (A * c0 + B * c1 + Cc * c2) + c1 * (B * c0 + D * c1 + E * c2) + c2 * (Cc * c0 + E * c1 + F * c2))
    h3 = cHc / (s * s) + 2.0 * (g0 * c0 + g1 * c1 + g2 * c2) / s + q0
    M[0, 0], M[0, 1], M[0, 2], M[0, 3] = H00, H01, H02, h0
    M[1, 1], M[1, 2], M[1, 3] = H11, H12, h1
    M[2, 2], M[2, 3] = H22, h2
    M[3, 3] = h3
    M[1, 0], M[2, 0], M[3, 0], M[2, 1], M[3, 1], M[3, 2] = H01, H02, h0, H12, h1, h2
    big = max(max(abs(H00), abs(H11)), max(abs(H22), abs(h3)))
    if not big > 0:
        return np.nan, np.nan, np.nan
    for a in range(4):
        for b in range(4):
            M[a, b] /= big
    k = jacobi_min_eigvec4(M, V)
    v3 = V[3, k]
    if v3 == 0.0:
        return np.nan, np.nan, np.nan
    return (V[0, k] / v3 - c0) / s, (V[1, k] / v3 - c1) / s, (V[2, k] / v3 - c2) / s
