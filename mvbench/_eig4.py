"""The cyclic Jacobi eigensolver of a symmetric 4×4, compiled by numba: the one shared by the
triangulation kernels (the homogeneous DLT's exact fallback: the smallest eigenvector) and the
closed-form Procrustes fit of :mod:`mvbench.metrics.procrustes` (Horn's quaternion: the largest
eigenvector, as the smallest of the negated matrix). No allocation, no LAPACK call."""

from __future__ import annotations

import math

import numba as nb

from mvbench._numba import OPT


@nb.njit(**OPT)
def jacobi_min_eigvec4(M, V):
    """Cyclic Jacobi on the symmetric 4×4 ``M`` (destroyed): ``V`` gets the eigenvectors (columns);
    returns the column of the smallest eigenvalue. Rotations until the off-diagonal mass is
    < 1e-30 of the total (≤ 15 sweeps; a 4×4 takes ~5). No allocation, no LAPACK call: this is
    the fallback of the triangulation's homogeneous DLT (a few % of two-view systems) and
    the rotation of the Procrustes fit."""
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
