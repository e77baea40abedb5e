"""The exact fallback of the DLT: the smallest eigenvector of a symmetric 4×4 by cyclic Jacobi
(no allocation, no LAPACK call), for the few systems whose Newton steps do not settle."""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench._eig4 import jacobi_min_eigvec4
from mvbench._numba import OPT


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
    H00, H01, H02, H11, H12, H22 = (
        A / (s * s),
        B / (s * s),
        Cc / (s * s),
        D / (s * s),
        E / (s * s),
        F / (s * s),
    )
    h0 = -(A * c0 + B * c1 + Cc * c2) / (s * s) - g0 / s  # Mw[i, 3]
    h1 = -(B * c0 + D * c1 + E * c2) / (s * s) - g1 / s
    h2 = -(Cc * c0 + E * c1 + F * c2) / (s * s) - g2 / s
    cHc = (
        c0 * (A * c0 + B * c1 + Cc * c2) + c1 * (B * c0 + D * c1 + E * c2) + c2 * (Cc * c0 + E * c1 + F * c2)
    )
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
