"""Stage 2 and the final solve: each camera's normal equations and the (homogeneous) DLT of a
weighted set of cameras, vectorised over a block's points.

A point's system is the tuple ``h = (A, B, Cc, D, E, F, g0, g1, g2, q0)`` of its weighted sums
(scaled frame): the 3×3 normal matrix ``H = [[A B Cc] [B D E] [Cc E F]]``, the right-hand side
``g`` and ``q0 = Σ|b|²``; ``fr = (c0, c1, c2, s)`` is the scaled frame (world ``X = c + s·X'``, mm).

The homogeneous DLT (the lab's code, aniposelib) takes the smallest eigenvector ``v`` of the
weighted 4×4 normal matrix of the rows acting on ``[X; 1]`` in *world mm*, i.e. it minimises the
Rayleigh quotient ``Q(X')/D(X')`` with ``Q = X'ᵀHX' − 2gᵀX' + q0`` the inhomogeneous objective
and ``D = 1 + |c + s·X'|²`` (the rows differ from the world rows by the uniform factor ``s``, which
leaves the eigenvector alone). Its stationarity condition is ``(H − μs²I)X' = g + μsc`` with
``μ = Q/D``; Newton's method on that secular equation in ``μ`` is ``μ ← Q(X')/D(X')`` then the
shifted 3×3 solve, started from the inhomogeneous solution (``μ = 0``). The secular function is
concave and decreasing below its pole (``H − μs²I`` positive definite), so once a step lands there
the iterates fall monotonically and quadratically onto the smallest root — the smallest
eigenvector.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench._numba import INLINE, OPT
from mvbench.triangulation._kernels._common import BLOCK
from mvbench.triangulation._kernels._eigen import homogeneous_exact

DET_RTOL = 1e-12
HOMOG_STEPS = 2  # Newton steps of the homogeneous DLT (unrolled; 3 measured several times slower: the loop over points stops vectorising)
HOMOG_SLOW_STEPS = 40  # the scalar continuation of the points whose unrolled steps did not settle
HOMOG_STEP_TOL = (
    1e-7  # scaled-frame units (~3e-4 mm on a 3 m rig): the last Newton step of the homogeneous DLT
)


@nb.njit(**OPT)
def normal_block(xs, ys, m, rig, nb_, G):
    """Each camera's normal equations ``G [C, 10·B]`` (entry ``k`` of point ``j`` at ``k·B + j``: 6
    unique matrix entries, the right-hand side, then ``|b|²``, which the homogeneous solve needs)
    from undistorted ``xs, ys [C, B]``; rows ``a·X' = b`` with ``a = x·R₃ − R₁``, ``b = t₁ − x·t₃``
    (and ``y`` with ``R₂, t₂``); exact zeros where ``m`` (usable) is 0. One flat row per camera
    (rows at constant offsets of one base) instead of ``[C, 10, B]``: the compiler then needs no
    run-time alias checks between ten rows, which kept the loops here and in :func:`solve_block`
    from vectorising (measured: the weighted sums 1.2 → 0.6 ms a 20k-point call)."""
    R, ts = rig.R, rig.ts
    L = BLOCK
    for c in range(G.shape[0]):
        g = G[c]
        r00, r01, r02, r10, r11, r12 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2], R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22, t0, t1, t2 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2], ts[c, 0], ts[c, 1], ts[c, 2]
        for j in range(nb_):
            ok = m[c, j] > 0
            x = xs[c, j] if ok else 0.0
            y = ys[c, j] if ok else 0.0
            a0, a1, a2 = x * r20 - r00, x * r21 - r01, x * r22 - r02
            c0, c1, c2 = y * r20 - r10, y * r21 - r11, y * r22 - r12
            b1, b2 = t0 - x * t2, t1 - y * t2
            # every entry computed before its select (VECTORISE_NOTE)
            g0, g1, g2, g3, g4 = (
                a0 * a0 + c0 * c0,
                a0 * a1 + c0 * c1,
                a0 * a2 + c0 * c2,
                a1 * a1 + c1 * c1,
                a1 * a2 + c1 * c2,
            )
            g5, g6, g7, g8, g9 = (
                a2 * a2 + c2 * c2,
                a0 * b1 + c0 * b2,
                a1 * b1 + c1 * b2,
                a2 * b1 + c2 * b2,
                b1 * b1 + b2 * b2,
            )
            g[j] = g0 if ok else 0.0
            g[1 * L + j] = g1 if ok else 0.0
            g[2 * L + j] = g2 if ok else 0.0
            g[3 * L + j] = g3 if ok else 0.0
            g[4 * L + j] = g4 if ok else 0.0
            g[5 * L + j] = g5 if ok else 0.0
            g[6 * L + j] = g6 if ok else 0.0
            g[7 * L + j] = g7 if ok else 0.0
            g[8 * L + j] = g8 if ok else 0.0
            g[9 * L + j] = g9 if ok else 0.0


@nb.njit(**OPT)
def sym3(A, B, Cc, D, E, F, g0, g1, g2):
    """Adjugate solve of [[A B C] [B D E] [C E F]] X = g: ``(X0, X1, X2, regular)``; regular is
    ``det > 1e-12·trace³`` (X is garbage where it is False)."""
    A00 = D * F - E * E
    A01 = Cc * E - B * F
    A02 = B * E - Cc * D
    A11 = A * F - Cc * Cc
    A12 = B * Cc - A * E
    A22 = A * D - B * B
    det = A * A00 + B * A01 + Cc * A02
    tr = A + D + F
    idet = 1.0 / det
    return (
        (A00 * g0 + A01 * g1 + A02 * g2) * idet,
        (A01 * g0 + A11 * g1 + A12 * g2) * idet,
        (A02 * g0 + A12 * g1 + A22 * g2) * idet,
        det > DET_RTOL * tr * tr * tr,
    )


@nb.njit(**INLINE)
def _system(S, j):
    """Point ``j``'s system ``h`` from the weighted sums ``S [10·B]`` (entry ``k`` at ``k·B + j``)."""
    L = BLOCK
    return (
        S[j],
        S[L + j],
        S[2 * L + j],
        S[3 * L + j],
        S[4 * L + j],
        S[5 * L + j],
        S[6 * L + j],
        S[7 * L + j],
        S[8 * L + j],
        S[9 * L + j],
    )


@nb.njit(**INLINE)
def homogeneous_step(h, fr, X0, X1, X2, good):
    """One Newton step of :func:`homogeneous`: ``(X0, X1, X2, good, |step|²)``."""
    A, B, Cc, D, E, F, g0, g1, g2, q0 = h
    c0, c1, c2, s = fr
    Q = (
        X0 * (A * X0 + B * X1 + Cc * X2)
        + X1 * (B * X0 + D * X1 + E * X2)
        + X2 * (Cc * X0 + E * X1 + F * X2)
        - 2.0 * (g0 * X0 + g1 * X1 + g2 * X2)
        + q0
    )
    w0, w1, w2 = c0 + s * X0, c1 + s * X1, c2 + s * X2
    # the shifted system (H − μs²I)Y = g + μs·c with μ = Q/Dn, multiplied through by Dn: the
    # same Y and positive definiteness with one division (the solve's) instead of two
    Dn = 1.0 + w0 * w0 + w1 * w1 + w2 * w2
    Qp = max(Q, 0.0)
    sh = Qp * s * s
    a, b, cc, d, e, f = Dn * A - sh, Dn * B, Dn * Cc, Dn * D - sh, Dn * E, Dn * F - sh
    pd = (
        (a > 0)
        & (a * d - b * b > 0)
        & (a * (d * f - e * e) - b * (b * f - e * cc) + cc * (b * e - d * cc) > 0)
    )
    Qs = Qp * s
    Y0, Y1, Y2, ok = sym3(a, b, cc, d, e, f, Dn * g0 + Qs * c0, Dn * g1 + Qs * c1, Dn * g2 + Qs * c2)
    ok = ok & pd & (abs(Y0) < np.inf) & (abs(Y1) < np.inf) & (abs(Y2) < np.inf)
    step2 = (Y0 - X0) * (Y0 - X0) + (Y1 - X1) * (Y1 - X1) + (Y2 - X2) * (Y2 - X2)
    return (Y0 if ok else X0), (Y1 if ok else X1), (Y2 if ok else X2), good & ok, step2


@nb.njit(**INLINE)
def homogeneous(h, fr, homog):
    """The DLT of one point from its system ``h`` (scaled frame ``fr``):
    ``(X0, X1, X2, regular, converged)``.

    ``HOMOG_STEPS`` Newton steps on the secular equation (module docstring), unrolled so the loops
    over points stay vectorised; ``homog`` False: the inhomogeneous solve. ``converged``: every
    shifted matrix was positive definite and the last step was < ``HOMOG_STEP_TOL`` (scaled units;
    the error left after it is ~its square); where it is False (systems with a gross outlier,
    whose eigenvector lies far away) the caller goes on (:func:`homogeneous_slow`). ``regular``:
    the unshifted system's test (:func:`sym3`)."""
    X0, X1, X2, reg = sym3(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8])
    if not homog:
        return X0, X1, X2, reg, True
    good = True
    st = 0.0
    for _ in range(HOMOG_STEPS):  # constant trip counts: fully unrolled
        X0, X1, X2, good, st = homogeneous_step(h, fr, X0, X1, X2, good)
    return X0, X1, X2, reg, good & (st < HOMOG_STEP_TOL * HOMOG_STEP_TOL)


@nb.njit(**INLINE)
def _rayleigh(h, fr, X0, X1, X2):
    """``μ = Q(X')/D(X')`` of :func:`homogeneous` (clamped at 0)."""
    A, B, Cc, D, E, F, g0, g1, g2, q0 = h
    c0, c1, c2, s = fr
    Q = (
        X0 * (A * X0 + B * X1 + Cc * X2)
        + X1 * (B * X0 + D * X1 + E * X2)
        + X2 * (Cc * X0 + E * X1 + F * X2)
        - 2.0 * (g0 * X0 + g1 * X1 + g2 * X2)
        + q0
    )
    w0, w1, w2 = c0 + s * X0, c1 + s * X1, c2 + s * X2
    return max(Q, 0.0) / (1.0 + w0 * w0 + w1 * w1 + w2 * w2)


@nb.njit(**INLINE)
def _shifted_solve(h, fr, mu):
    """``X'(μ)`` of :func:`homogeneous` and whether ``H − μs²I`` is positive definite."""
    A, B, Cc, D, E, F, g0, g1, g2, q0 = h
    c0, c1, c2, s = fr
    sh = mu * s * s
    a, d, f = A - sh, D - sh, F - sh
    pd = (
        (a > 0)
        & (a * d - B * B > 0)
        & (a * (d * f - E * E) - B * (B * f - E * Cc) + Cc * (B * E - d * Cc) > 0)
    )
    Y0, Y1, Y2, ok = sym3(a, B, Cc, d, E, f, g0 + mu * s * c0, g1 + mu * s * c1, g2 + mu * s * c2)
    ok = ok & pd & (abs(Y0) < np.inf) & (abs(Y1) < np.inf) & (abs(Y2) < np.inf)
    return Y0, Y1, Y2, ok


@nb.njit(**OPT)
def homogeneous_slow(h, fr, M, V, tol=HOMOG_STEP_TOL, S0=np.nan, S1=np.nan, S2=np.nan):
    """Where the unrolled steps of :func:`homogeneous` did not settle: safeguarded Newton on the
    secular equation, then the 4×4 eigensolver (:func:`homogeneous_exact`) if that has not
    converged after ``HOMOG_SLOW_STEPS``. The secular function is concave and decreasing below the
    pole, ``μ = Q/D`` of any point is ≥ the root ``μ*``, and ``μ < μ*`` exactly where ``Q/D > μ``
    at ``X'(μ)``; so a Newton step that lands beyond the pole (``H − μs²I`` not positive definite)
    is halved back towards the largest ``μ`` known to lie left of the root (which holds from any
    start: a finite ``S`` is started from instead of the inhomogeneous solution, e.g. a pair's
    inverse-iteration estimate). Scratch ``M, V [4, 4]``. Returns the point."""
    if math.isfinite(S0) and math.isfinite(S1) and math.isfinite(S2):
        X0, X1, X2 = S0, S1, S2
    else:
        X0, X1, X2, _ = sym3(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8])
    lo = 0.0  # ψ(0) ≥ 0: left of (or at) the root
    mu = _rayleigh(h, fr, X0, X1, X2)
    tol2 = tol * tol  # HOMOG_STEP_TOL; PAIR_STEP_TOL for a pair's point
    for _ in range(HOMOG_SLOW_STEPS):
        Y0, Y1, Y2, ok = _shifted_solve(h, fr, mu)
        if not ok:
            mu = 0.5 * (lo + mu)  # beyond the pole: back towards the left bracket
            continue
        st = (Y0 - X0) * (Y0 - X0) + (Y1 - X1) * (Y1 - X1) + (Y2 - X2) * (Y2 - X2)
        X0, X1, X2 = Y0, Y1, Y2
        nxt = _rayleigh(h, fr, X0, X1, X2)
        if nxt > mu:
            lo = mu  # left of the root
        elif st < tol2:
            return X0, X1, X2
        mu = nxt
    return homogeneous_exact(h, fr, M, V)


@nb.njit(**INLINE)
def _solve_loop(S, nb_, X, slow_out, fr, homog):
    """The solve loop of :func:`solve_block`, inlined there with a constant ``homog`` (with a
    run-time flag the compiler keeps both solves in one loop body); ``slow_out [B]`` 1 where the
    slow path must finish; returns their count."""
    n_slow = 0
    for j in range(nb_):
        h = _system(S, j)
        X0, X1, X2, reg, conv = homogeneous(h, fr, homog)
        X[0, j] = X0 if reg else np.nan
        X[1, j] = X1 if reg else np.nan
        X[2, j] = X2 if reg else np.nan
        slow = reg & ~conv
        slow_out[j] = 1.0 if slow else 0.0
        n_slow += slow
    return n_slow


@nb.njit(**INLINE)
def _continue_loop(S, nb_, X, flag, fr):
    """``HOMOG_STEPS`` more Newton steps of :func:`homogeneous` from ``X``, for every point of the
    block (branch-free, so vectorised); a point flagged for the slow path (``flag [B]`` > 0) whose
    steps are all positive definite and whose last step is < ``HOMOG_STEP_TOL`` takes the new point
    and is unflagged, every other point keeps its own. Returns the number still flagged. (With 5 %
    gross outliers ~19 % of the final solves need more than the unrolled steps, nearly all of them
    3 or 4 Newton steps in all, measured; the scalar slow path took ~0.2 µs each.)"""
    tol2 = HOMOG_STEP_TOL * HOMOG_STEP_TOL
    n_slow = 0
    for j in range(nb_):
        h = _system(S, j)
        X0, X1, X2 = X[0, j], X[1, j], X[2, j]
        good = True
        st = 0.0
        for _ in range(HOMOG_STEPS):  # constant trip counts: fully unrolled
            X0, X1, X2, good, st = homogeneous_step(h, fr, X0, X1, X2, good)
        done = (flag[j] > 0) & good & (st < tol2)
        X[0, j] = X0 if done else X[0, j]
        X[1, j] = X1 if done else X[1, j]
        X[2, j] = X2 if done else X[2, j]
        flag[j] = 0.0 if done else flag[j]
        n_slow += flag[j] > 0
    return n_slow


@nb.njit(**OPT)
def solve_block(G, w, m, nb_, X, S, wmax, rig, homog, M4):
    """Weighted DLT of every point of the block: rows × w (normal matrix × w², weights normalised by
    the largest usable one, so tiny weights cannot underflow), homogeneous where ``homog``
    (:func:`homogeneous`; else inhomogeneous); ``X [3, B]`` scaled frame, NaN where singular or no
    weight > 0. Scratch ``S [10·B]`` (the weighted sums, laid out as a row of ``G``), ``wmax [B]``, ``M4 [2, 4, 4]``; every
    loop runs over the points."""
    C = G.shape[0]
    for j in range(nb_):
        wmax[j] = 0.0
    for c in range(C):
        for j in range(nb_):
            q = w[c, j] if m[c, j] > 0 else 0.0
            wmax[j] = max(wmax[j], q)
    for j in range(nb_):
        inv = 1.0 / wmax[j]
        wmax[j] = inv if wmax[j] > 0 else 0.0
    L = BLOCK
    for k in range(10 * L):
        S[k] = 0.0
    for c in range(C):
        g = G[c]
        for j in range(nb_):
            q = w[c, j] * wmax[j]
            q = q if m[c, j] > 0 else 0.0
            q *= q
            S[j] += q * g[j]
            S[1 * L + j] += q * g[1 * L + j]
            S[2 * L + j] += q * g[2 * L + j]
            S[3 * L + j] += q * g[3 * L + j]
            S[4 * L + j] += q * g[4 * L + j]
            S[5 * L + j] += q * g[5 * L + j]
            S[6 * L + j] += q * g[6 * L + j]
            S[7 * L + j] += q * g[7 * L + j]
            S[8 * L + j] += q * g[8 * L + j]
            S[9 * L + j] += q * g[9 * L + j]
    fr = (rig.center[0], rig.center[1], rig.center[2], rig.scale)
    if homog:
        n_slow = _solve_loop(S, nb_, X, wmax, fr, True)
        if n_slow > 0:
            n_slow = _continue_loop(S, nb_, X, wmax, fr)
    else:
        n_slow = _solve_loop(S, nb_, X, wmax, fr, False)
    if n_slow > 0:
        for j in range(nb_):
            if wmax[j] > 0:
                h = _system(S, j)
                X[0, j], X[1, j], X[2, j] = homogeneous_slow(h, fr, M4[0], M4[1])
