"""Stage 3 of the published method: the two-view DLT of every camera pair of every point
(homogeneous: float32 inverse iteration on the correction of the float64 inhomogeneous point),
stored in float32 (the pair points only enter through the σ = 150 mm weights)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench.triangulation._kernels._common import INLINE, OPT
from mvbench.triangulation._kernels._solve import homogeneous_slow, sym3

PAIR_INVERSE_STEPS = 4  # inverse-iteration steps of a pair's point (float32, only feeds the σ = 150 mm weights)
PAIR_TOL = 1e-5  # scaled units (~0.03 mm on a 3 m rig): the estimated error a pair's point may keep
PAIR_STEP_TOL = 1e-4  # the slow path's last Newton step for a pair (scaled units; the error after it ≤ ~3e-3 mm, measured)


@nb.njit(**INLINE)
def pair_homogeneous(h, fr, X0, X1, X2, reg):
    """The homogeneous DLT of a pair's point (:func:`mvbench.triangulation._kernels._solve.homogeneous`): inverse iteration
    on the generalised problem ``M'v = λWv`` (``M' = [[H, −g], [−gᵀ, q0]]``, ``W`` the matrix of
    ``D``) as a float32 correction ``Δ`` of the float64 inhomogeneous solution ``X0 = H⁻¹g``.

    By block elimination with ``H⁻¹`` one step ``v ← M'⁻¹Wv`` (normalised to ``[X0 + Δ; 1]``) is
    ``Δ ← Q₀s·H⁻¹(w₀ + sΔ) / (D₀ + s·w₀ᵀΔ)`` with ``w₀ = c + s·X0``, ``D₀ = 1 + |w₀|²`` and
    ``Q₀ = q0 − gᵀX0`` (the only cancellation, taken once in float64): no new factorisation, one
    division per step, ``Δ`` small beside ``X0`` (and the pair point is stored in float32 anyway).
    The error falls by the ratio ``ρ`` of the two smallest eigenvalues per step (≪ 1 but for a few
    % of two-view systems with a gross outlier). ``PAIR_INVERSE_STEPS`` steps, unrolled;
    ``converged`` where the last step is < 1e-6 scaled units, or where the last two steps shrink by
    ``ρ < ½`` and leave an estimated error ``st·ρ/(1 − ρ)`` < ``PAIR_TOL``; the rest (~2 % of the
    pairs with 5 % outliers) go to the slow path. Returns ``(X0, X1, X2, regular, converged)``."""
    A, B, Cc, D, E, F, g0, g1, g2, q0 = h
    c0, c1, c2, s = fr
    f32 = np.float32
    w0, w1, w2 = c0 + s * X0, c1 + s * X1, c2 + s * X2
    Dn0 = f32(1.0 + w0 * w0 + w1 * w1 + w2 * w2)
    q = f32(max(q0 - (g0 * X0 + g1 * X1 + g2 * X2), 0.0) * s)
    a, b, cc, d, e, f = f32(A), f32(B), f32(Cc), f32(D), f32(E), f32(F)
    v0, v1, v2, sf = f32(w0), f32(w1), f32(w2), f32(s)
    A00, A01, A02 = d * f - e * e, cc * e - b * f, b * e - cc * d  # adjugate of H (float32)
    A11, A12, A22 = a * f - cc * cc, b * cc - a * e, a * d - b * b
    idet = f32(1.0) / (a * A00 + b * A01 + cc * A02)
    zero = f32(0.0)
    d0 = d1 = d2 = zero
    st = st_prev = zero
    for _ in range(PAIR_INVERSE_STEPS):  # constant trip count: unrolled
        u0, u1, u2 = v0 + sf * d0, v1 + sf * d1, v2 + sf * d2
        r = q * idet / (Dn0 + sf * (v0 * d0 + v1 * d1 + v2 * d2))
        y0 = (A00 * u0 + A01 * u1 + A02 * u2) * r
        y1 = (A01 * u0 + A11 * u1 + A12 * u2) * r
        y2 = (A02 * u0 + A12 * u1 + A22 * u2) * r
        st_prev = st
        st = (y0 - d0) * (y0 - d0) + (y1 - d1) * (y1 - d1) + (y2 - d2) * (y2 - d2)
        d0, d1, d2 = y0, y1, y2
    tol2 = f32(PAIR_TOL * PAIR_TOL)
    conv = (st < f32(1e-12)) | ((f32(4.0) * st < st_prev) & (f32(4.0) * st * st < tol2 * st_prev))
    fin = (abs(d0) < np.inf) & (abs(d1) < np.inf) & (abs(d2) < np.inf)
    return (X0 + np.float64(d0), X1 + np.float64(d1), X2 + np.float64(d2), reg, conv & fin)


@nb.njit(**INLINE)
def _pair_system(G, a, b, j):
    """The system of pair ``(a, b)`` at point ``j``: the sum of the two cameras' normal equations."""
    return (G[a, 0, j] + G[b, 0, j], G[a, 1, j] + G[b, 1, j], G[a, 2, j] + G[b, 2, j], G[a, 3, j] + G[b, 3, j],
            G[a, 4, j] + G[b, 4, j], G[a, 5, j] + G[b, 5, j], G[a, 6, j] + G[b, 6, j], G[a, 7, j] + G[b, 7, j],
            G[a, 8, j] + G[b, 8, j], G[a, 9, j] + G[b, 9, j])


@nb.njit(**INLINE)
def _pairs_loop(G, m, a, b, i, nb_, Q, qm, fr, homog):
    """The loop over the points of :func:`pairs_block` for pair ``i = (a, b)``, inlined there with a
    constant ``homog`` (with a run-time flag the compiler keeps both solves in one loop body);
    returns the number of points left to the slow path."""
    n_slow = 0
    for j in range(nb_):
        h = _pair_system(G, a, b, j)
        X0, X1, X2, reg = sym3(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8])
        conv = True
        if homog:
            X0, X1, X2, reg, conv = pair_homogeneous(h, fr, X0, X1, X2, reg)
        ok = reg & (m[a, j] > 0) & (m[b, j] > 0) & (abs(X0) < np.inf) & (abs(X1) < np.inf) & (abs(X2) < np.inf)
        Q[0, i, j] = np.float32(X0) if ok else np.float32(0.0)
        Q[1, i, j] = np.float32(X1) if ok else np.float32(0.0)
        Q[2, i, j] = np.float32(X2) if ok else np.float32(0.0)
        slow = ok & ~conv
        qm[i, j] = np.float32(2.0) if slow else (np.float32(1.0) if ok else np.float32(0.0))
        n_slow += slow
    return n_slow


@nb.njit(**OPT)
def pairs_block(G, m, pa, pb, nb_, Q, qm, rig, homog, M4):
    """Two-view DLT of every pair ``(pa[i], pb[i])`` (homogeneous where ``homog``), solved in float64
    and stored in float32: ``Q [3, K, B]`` (0 where invalid) and ``qm [K, B]`` (1 where both
    detections are usable and the system is regular). Scratch ``M4 [2, 4, 4]``."""
    fr = (rig.center[0], rig.center[1], rig.center[2], rig.scale)
    for i in range(pa.shape[0]):
        a, b = pa[i], pb[i]
        if homog:
            n_slow = _pairs_loop(G, m, a, b, i, nb_, Q, qm, fr, True)
        else:
            n_slow = _pairs_loop(G, m, a, b, i, nb_, Q, qm, fr, False)
        if n_slow > 0:  # the exact 4×4 eigenvector where the inverse iteration did not settle (rare)
            for j in range(nb_):
                if qm[i, j] > 1:
                    X0, X1, X2 = homogeneous_slow(_pair_system(G, a, b, j), fr, M4[0], M4[1], PAIR_STEP_TOL,
                                                  np.float64(Q[0, i, j]), np.float64(Q[1, i, j]),
                                                  np.float64(Q[2, i, j]))
                    ok = math.isfinite(X0) and math.isfinite(X1) and math.isfinite(X2)
                    Q[0, i, j] = np.float32(X0) if ok else np.float32(0.0)
                    Q[1, i, j] = np.float32(X1) if ok else np.float32(0.0)
                    Q[2, i, j] = np.float32(X2) if ok else np.float32(0.0)
                    qm[i, j] = np.float32(1.0) if ok else np.float32(0.0)
