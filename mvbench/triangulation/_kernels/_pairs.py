"""Stage 3 of the published method: the two-view DLT of every camera pair of every point
(homogeneous: float32 inverse iteration on the correction of the float64 inhomogeneous point),
stored in float32 (the pair points only enter through the σ = 150 mm weights)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench._numba import INLINE, OPT
from mvbench.triangulation._kernels._common import BLOCK
from mvbench.triangulation._kernels._solve import (
    DET_RTOL,
    HOMOG_STEPS,
    homogeneous_slow,
    homogeneous_step,
    sym3,
)

PAIR_INVERSE_STEPS = (
    4  # inverse-iteration steps (float32) of a pair's point that the first step does not settle
)
PAIR_RHO_SAFETY = 4.0  # the one-step test's margin on the a-priori bound of the convergence ratio
PAIR_TOL = 1e-5  # scaled units (~0.03 mm on a 3 m rig): the estimated error a pair's point may keep
PAIR_STEP_TOL = 1e-4  # the slow path's last Newton step for a pair (scaled units; the error after it ≤ ~3e-3 mm, measured)


@nb.njit(**INLINE)
def _pair_system(G, a, b, j):
    """The system of pair ``(a, b)`` at point ``j``: the sum of the two cameras' normal equations
    (``G [C, 10·BLOCK]``, :func:`mvbench.triangulation._kernels._solve.normal_block`)."""
    L = BLOCK
    ga, gb = G[a], G[b]
    return (
        ga[j] + gb[j],
        ga[L + j] + gb[L + j],
        ga[2 * L + j] + gb[2 * L + j],
        ga[3 * L + j] + gb[3 * L + j],
        ga[4 * L + j] + gb[4 * L + j],
        ga[5 * L + j] + gb[5 * L + j],
        ga[6 * L + j] + gb[6 * L + j],
        ga[7 * L + j] + gb[7 * L + j],
        ga[8 * L + j] + gb[8 * L + j],
        ga[9 * L + j] + gb[9 * L + j],
    )


@nb.njit(**INLINE)
def _pairs_loop(G, m, a, b, i, nb_, Q, qm):
    """The inhomogeneous loop over the points of :func:`pairs_block` for pair ``i = (a, b)`` (see
    :func:`_pairs_loop_homogeneous`)."""
    for j in range(nb_):
        h = _pair_system(G, a, b, j)
        X0, X1, X2, reg = sym3(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8])
        ok = (
            reg & (m[a, j] > 0) & (m[b, j] > 0) & (abs(X0) < np.inf) & (abs(X1) < np.inf) & (abs(X2) < np.inf)
        )
        Y0, Y1, Y2 = np.float32(X0), np.float32(X1), np.float32(X2)  # before the selects: VECTORISE_NOTE
        Q[0, i, j] = Y0 if ok else np.float32(0.0)
        Q[1, i, j] = Y1 if ok else np.float32(0.0)
        Q[2, i, j] = Y2 if ok else np.float32(0.0)
        qm[i, j] = np.float32(1.0) if ok else np.float32(0.0)


@nb.njit(**INLINE)
def _pairs_loop_homogeneous(G, m, a, b, i, nb_, Q, qm, fr, P, C_, cij, n_cont):
    """The homogeneous DLT of pair ``i = (a, b)`` at every point of the block: inverse iteration
    on the generalised problem ``M'v = λWv`` (``M' = [[H, −g], [−gᵀ, q0]]``, ``W`` the matrix of
    ``D``, :mod:`mvbench.triangulation._kernels._solve`) as a float32 correction ``Δ`` of the
    float64 inhomogeneous solution ``X0 = H⁻¹g``.

    By block elimination with ``H⁻¹`` one step ``v ← M'⁻¹Wv`` (normalised to ``[X0 + Δ; 1]``) is
    ``Δ ← Q₀s·H⁻¹(w₀ + sΔ) / (D₀ + s·w₀ᵀΔ)`` with ``w₀ = c + s·X0``, ``D₀ = 1 + |w₀|²`` and
    ``Q₀ = q0 − gᵀX0`` (the only cancellation, taken once in float64): no new factorisation, one
    division per step, ``Δ`` small beside ``X0`` (and the pair point is stored in float32 anyway).
    The error falls by the ratio ``ρ`` of the two smallest eigenvalues per step, and ``ρ`` has an
    a-priori bound: ``λ₁ ≤ Q₀/D₀`` (the Rayleigh quotient at ``X0``) and, by interlacing with the
    pencil restricted to ``[X; 0]``, ``λ₂ ≥ λ_min(H)/s² ≥ 4·det H/(s² tr² H)``, so
    ``ρ ≤ ρ̂ = Q₀s²·tr²H/(4·D₀·det H)`` (≪ 1 but for two-view systems with a gross outlier or
    nearly parallel rays). After the first step (from ``Δ = 0``) the error left is ≈ ``ρ|Δ₁|/(1 −
    ρ)``: a point is settled there where ``PAIR_RHO_SAFETY·ρ̂ < ½`` and ``2·PAIR_RHO_SAFETY·ρ̂·|Δ₁| <
    PAIR_TOL`` (measured on the benchmark's data: 99.9 % of the pairs clean, 93 % with 5 %
    outliers, each within 1.1e-6 scaled units of the four-step point). The others are gathered
    (``C_ [14, B]``, ``cij [2, B]``: pair, point; ``n_cont`` of them so far) for
    :func:`_more_steps`, ``B`` at a time.

    Loops over the points: the float64 part (sums, inhomogeneous solve by the adjugate as in
    :func:`sym3`, ``H⁻¹``, ``Q₀``, ``ρ̂``'s numerator) into the float32 scratch ``P [19·BLOCK]``
    (flat, rows at constant offsets: no run-time alias checks); the first step with that ``H⁻¹``
    (rounded once from float64: no adjugate and no division per point there), all float32 (so it
    vectorises twice as wide as a mixed loop), straight into ``Q, qm``; the gather. Returns the
    new ``n_cont``."""
    f32 = np.float32
    c0, c1, c2, s = fr
    L = BLOCK  # P is flat [19·BLOCK]: rows at constant offsets of one base, so no run-time alias checks
    for j in range(nb_):
        h = _pair_system(G, a, b, j)
        A, B_, Cc, D, E, F = h[0], h[1], h[2], h[3], h[4], h[5]
        A00, A01, A02 = D * F - E * E, Cc * E - B_ * F, B_ * E - Cc * D  # adjugate of H, as in sym3
        A11, A12, A22 = A * F - Cc * Cc, B_ * Cc - A * E, A * D - B_ * B_
        det = A * A00 + B_ * A01 + Cc * A02
        tr = A + D + F
        idet = 1.0 / det
        g0, g1, g2 = h[6], h[7], h[8]
        X0 = (A00 * g0 + A01 * g1 + A02 * g2) * idet
        X1 = (A01 * g0 + A11 * g1 + A12 * g2) * idet
        X2 = (A02 * g0 + A12 * g1 + A22 * g2) * idet
        reg = det > DET_RTOL * tr * tr * tr
        ok = (
            reg & (m[a, j] > 0) & (m[b, j] > 0) & (abs(X0) < np.inf) & (abs(X1) < np.inf) & (abs(X2) < np.inf)
        )
        w0, w1, w2 = c0 + s * X0, c1 + s * X1, c2 + s * X2
        Q0s = max(h[9] - (g0 * X0 + g1 * X1 + g2 * X2), 0.0) * s
        P[j] = f32(A00 * idet)  # H⁻¹ (float64, rounded once) for the float32 iteration
        P[L + j] = f32(A01 * idet)
        P[2 * L + j] = f32(A02 * idet)
        P[3 * L + j] = f32(A11 * idet)
        P[4 * L + j] = f32(A12 * idet)
        P[5 * L + j] = f32(A22 * idet)
        P[6 * L + j] = f32(w0)
        P[7 * L + j] = f32(w1)
        P[8 * L + j] = f32(w2)
        P[9 * L + j] = f32(1.0 + w0 * w0 + w1 * w1 + w2 * w2)
        P[10 * L + j] = f32(Q0s)
        P[11 * L + j] = f32(X0)
        P[12 * L + j] = f32(X1)
        P[13 * L + j] = f32(X2)
        P[14 * L + j] = f32(1.0) if ok else f32(0.0)
        rho_num = Q0s * s * tr * tr * idet * 0.25  # ρ̂·D₀
        P[15 * L + j] = f32(rho_num) if reg else f32(np.inf)
    zero, one, three = f32(0.0), f32(1.0), f32(3.0)
    tol2 = f32(PAIR_TOL * PAIR_TOL)
    k2 = f32(4.0 * PAIR_RHO_SAFETY * PAIR_RHO_SAFETY)
    for j in range(nb_):  # the first step, from Δ = 0
        H00, H01, H02, H11, H12, H22 = P[j], P[L + j], P[2 * L + j], P[3 * L + j], P[4 * L + j], P[5 * L + j]
        v0, v1, v2, q = P[6 * L + j], P[7 * L + j], P[8 * L + j], P[10 * L + j]
        iD = one / P[9 * L + j]
        r = q * iD
        d0 = (H00 * v0 + H01 * v1 + H02 * v2) * r
        d1 = (H01 * v0 + H11 * v1 + H12 * v2) * r
        d2 = (H02 * v0 + H12 * v1 + H22 * v2) * r
        rho = P[15 * L + j] * iD
        st = d0 * d0 + d1 * d1 + d2 * d2
        done = (
            (f32(PAIR_RHO_SAFETY) * rho < f32(0.5))
            & (k2 * rho * rho * st < tol2)
            & (abs(d0 + d1 + d2) < np.inf)
        )
        ok = P[14 * L + j] > zero
        Y0, Y1, Y2 = P[11 * L + j] + d0, P[12 * L + j] + d1, P[13 * L + j] + d2  # before the selects
        Q[0, i, j] = Y0 if ok else zero
        Q[1, i, j] = Y1 if ok else zero
        Q[2, i, j] = Y2 if ok else zero
        flag = one if done else three
        qm[i, j] = flag if ok else zero
    for j in range(nb_):  # gather the unsettled (a few %, scalar)
        if qm[i, j] > f32(2.0):
            for r in range(14):  # H⁻¹, w₀, D₀, Q₀s, X0
                C_[r, n_cont] = P[r * L + j]
            cij[0, n_cont], cij[1, n_cont] = i, j
            n_cont += 1
            if n_cont == BLOCK:
                _more_steps(C_, cij, n_cont, Q, qm, np.float32(s))
                n_cont = 0
    return n_cont


@nb.njit(**OPT)
def _more_steps(C_, cij, n, Q, qm, sf):
    """``PAIR_INVERSE_STEPS`` inverse-iteration steps from ``Δ = 0`` (:func:`_pairs_loop_homogeneous`)
    for the ``n`` gathered pair points one step did not settle (``C_ [14, B]``: ``H⁻¹``, ``w₀``,
    ``D₀``, ``Q₀s``, ``X0``; ``cij [2, B]``: pair, point), in a loop over them that vectorises:
    settled (``qm`` 1) where the last step is < 1e-6 scaled units, or where the last two steps
    shrink by ``ρ < ½`` and leave an estimated error ``st·ρ/(1 − ρ)`` < ``PAIR_TOL``; the rest
    (~2 % of the pairs with 5 % outliers) get ``qm`` 2, for the slow path. Results into ``Q``."""
    f32 = np.float32
    zero, one, two = f32(0.0), f32(1.0), f32(2.0)
    tol2 = f32(PAIR_TOL * PAIR_TOL)
    for k in range(n):
        H00, H01, H02, H11, H12, H22 = C_[0, k], C_[1, k], C_[2, k], C_[3, k], C_[4, k], C_[5, k]
        v0, v1, v2, Dn0, q = C_[6, k], C_[7, k], C_[8, k], C_[9, k], C_[10, k]
        d0 = d1 = d2 = zero
        st = st_prev = zero
        for _ in range(PAIR_INVERSE_STEPS):  # constant trip count: unrolled
            u0, u1, u2 = v0 + sf * d0, v1 + sf * d1, v2 + sf * d2
            r = q / (Dn0 + sf * (v0 * d0 + v1 * d1 + v2 * d2))
            y0 = (H00 * u0 + H01 * u1 + H02 * u2) * r
            y1 = (H01 * u0 + H11 * u1 + H12 * u2) * r
            y2 = (H02 * u0 + H12 * u1 + H22 * u2) * r
            st_prev = st
            st = (y0 - d0) * (y0 - d0) + (y1 - d1) * (y1 - d1) + (y2 - d2) * (y2 - d2)
            d0, d1, d2 = y0, y1, y2
        conv = (st < f32(1e-12)) | ((f32(4.0) * st < st_prev) & (f32(4.0) * st * st < tol2 * st_prev))
        conv = conv & (abs(d0) < np.inf) & (abs(d1) < np.inf) & (abs(d2) < np.inf)
        C_[0, k], C_[1, k], C_[2, k] = C_[11, k] + d0, C_[12, k] + d1, C_[13, k] + d2  # over H⁻¹ (done with)
        C_[3, k] = one if conv else two
    for k in range(n):
        i, j = cij[0, k], cij[1, k]
        Q[0, i, j], Q[1, i, j], Q[2, i, j] = C_[0, k], C_[1, k], C_[2, k]
        qm[i, j] = C_[3, k]


@nb.njit(**OPT)
def _finish_slow(G, pa, pb, Q, qm, fr, M4, H, lanes, n):
    """The ``n`` unsettled pair points listed in ``lanes [2, B]`` (pair, point): two Newton steps
    on the secular equation (:func:`mvbench.triangulation._kernels._solve.homogeneous_step`, as the
    final solve's) for all of them at once from their inverse-iteration estimate — a loop over the
    gathered systems ``H [14, B]`` (system, start, settled flag) that vectorises, where ~80 %
    settle (5 % outliers, measured) — then the scalar safeguarded path (:func:`homogeneous_slow`)
    for the rest. A point is taken where every shifted matrix was positive definite and the last
    step is < ``PAIR_STEP_TOL``."""
    for k in range(n):  # gather the systems and the starts
        i, j = lanes[0, k], lanes[1, k]
        h = _pair_system(G, pa[i], pb[i], j)
        for r in range(10):
            H[r, k] = h[r]
        H[10, k], H[11, k], H[12, k] = np.float64(Q[0, i, j]), np.float64(Q[1, i, j]), np.float64(Q[2, i, j])
    tol2 = PAIR_STEP_TOL * PAIR_STEP_TOL
    for k in range(n):  # vectorised over the gathered points
        h = (H[0, k], H[1, k], H[2, k], H[3, k], H[4, k], H[5, k], H[6, k], H[7, k], H[8, k], H[9, k])
        X0, X1, X2 = H[10, k], H[11, k], H[12, k]
        good = True
        st = 0.0
        for _ in range(HOMOG_STEPS):  # constant trip count: unrolled
            X0, X1, X2, good, st = homogeneous_step(h, fr, X0, X1, X2, good)
        H[10, k], H[11, k], H[12, k] = X0, X1, X2
        H[13, k] = 1.0 if good & (st < tol2) else 0.0
    for k in range(n):
        i, j = lanes[0, k], lanes[1, k]
        X0, X1, X2 = H[10, k], H[11, k], H[12, k]
        if H[13, k] == 0.0:
            X0, X1, X2 = homogeneous_slow(
                _pair_system(G, pa[i], pb[i], j), fr, M4[0], M4[1], PAIR_STEP_TOL, X0, X1, X2
            )
        ok = math.isfinite(X0) and math.isfinite(X1) and math.isfinite(X2)
        Q[0, i, j] = np.float32(X0) if ok else np.float32(0.0)
        Q[1, i, j] = np.float32(X1) if ok else np.float32(0.0)
        Q[2, i, j] = np.float32(X2) if ok else np.float32(0.0)
        qm[i, j] = np.float32(1.0) if ok else np.float32(0.0)


@nb.njit(**OPT)
def pairs_block(G, m, pa, pb, nb_, Q, qm, rig, homog, M4, P, scratch):
    """Two-view DLT of every pair ``(pa[i], pb[i])`` (homogeneous where ``homog``), solved in float64
    and stored in float32: ``Q [3, K, B]`` (0 where invalid) and ``qm [K, B]`` (1 where both
    detections are usable and the system is regular). The pair points one inverse-iteration step
    does not settle are gathered across the block's pairs for :func:`_more_steps`, and those
    still unsettled after it (~2 % with 5 % outliers) for :func:`_finish_slow`, ``B`` at a time.
    Scratch ``M4 [2, 4, 4]``, ``P [16·B]`` float32, ``scratch = (H [14, B], lanes [2, B] int64,
    C_ [14, B] float32, cij [2, B] int64)``."""
    H, lanes, C_, cij = scratch
    fr = (rig.center[0], rig.center[1], rig.center[2], rig.scale)
    K = pa.shape[0]
    n_cont = 0
    for i in range(K):
        if homog:
            n_cont = _pairs_loop_homogeneous(G, m, pa[i], pb[i], i, nb_, Q, qm, fr, P, C_, cij, n_cont)
        else:
            _pairs_loop(G, m, pa[i], pb[i], i, nb_, Q, qm)
    if n_cont > 0:
        _more_steps(C_, cij, n_cont, Q, qm, np.float32(rig.scale))
    if not homog:
        return
    n = 0
    for i in range(K):
        for j in range(nb_):
            if qm[i, j] > 1:
                lanes[0, n], lanes[1, n] = i, j
                n += 1
                if n == BLOCK:
                    _finish_slow(G, pa, pb, Q, qm, fr, M4, H, lanes, n)
                    n = 0
    if n > 0:
        _finish_slow(G, pa, pb, Q, qm, fr, M4, H, lanes, n)
