"""Stage 4 of the published method: Weiszfeld's geometric median of each point's pair points
(float32, over-relaxed, converged lanes compacted away)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench._numba import FASTMATH, FASTMATH_INLINE, OPT
from mvbench.triangulation._kernels._common import BLOCK

WEISZFELD_MAX_ITER = 100
WEISZFELD_TOL_MM = 1e-2
WEISZFELD_EPS = 1e-12
WEISZFELD_RELAX = (
    1.5  # over-relaxed Weiszfeld steps (1 ≤ λ < 2 keeps the descent; ~30 % fewer iterations here)
)
COMPACT = 4  # compact the Weiszfeld lanes once ≤ 1/COMPACT of them are still live
LANES = 8  # float32 lanes of an AVX2 vector: the compacted lanes are padded to a multiple of it


@nb.njit(**OPT)
def _row_sums(A, nb_, out):
    """``out[:nb_] = Σ_i A[i, :nb_]``, summed in the order of ``i`` (one written array per loop, so
    it vectorises). Four rows per pass: one load and store of ``out`` per four additions instead of
    per one (the loop is bound by the stores: 2.3 → 1.4 µs for the four sums of a block)."""
    K = A.shape[0]
    K4 = K - K % 4
    for j in range(nb_):
        out[j] = 0.0
    for i in range(0, K4, 4):
        for j in range(nb_):
            out[j] = (((out[j] + A[i, j]) + A[i + 1, j]) + A[i + 2, j]) + A[i + 3, j]
    for i in range(K4, K):
        for j in range(nb_):
            out[j] += A[i, j]


@nb.njit(**FASTMATH_INLINE)
def _inv_dist(Q, qm, i, l, z0, z1, z2, eps2):
    """``(q, d0, d1, d2)``: pair ``i``'s offset from ``z`` at lane ``l`` and its weight ``qm / |d|``."""
    d0, d1, d2 = Q[0, i, l] - z0, Q[1, i, l] - z1, Q[2, i, l] - z2
    return qm[i, l] / math.sqrt(max(d0 * d0 + d1 * d1 + d2 * d2, eps2)), d0, d1, d2


@nb.njit(**FASTMATH)
def _weiszfeld_sweep(Q, qm, z, s, K, L, eps2):
    """One Weiszfeld sweep over the first ``L`` columns: ``s[0] = Σ 1/d``, ``s[1, 2, 4] = Σ (q − z)/d``
    (``d`` floored at √eps2). Four pairs per pass over the lanes, so the sums and ``z`` stay in
    registers for four pairs (the loop is bound by memory traffic, not arithmetic). The only
    approximate-math code of the kernels (``1/√`` is the hardware estimate refined by one Newton
    step, ~1e-7 relative, float32 anyway).

    ``s [5, BLOCK]`` is written through a flat view, its rows at constant offsets, with an unsigned
    lane index: the run-time alias checks of four separately addressed rows against the 19 rows
    read kept loops of fewer than 16 lanes scalar (docs/internals.md, "Why the kernels are written
    as they are")."""
    for l in range(L):
        s[0, l] = s[1, l] = s[2, l] = s[4, l] = np.float32(0.0)
    sf = s.reshape(s.size)
    u = np.uint64
    B1, B2, B4 = u(BLOCK), u(2 * BLOCK), u(4 * BLOCK)
    K4 = K - K % 4
    for i in range(0, K4, 4):
        for l in range(u(L)):  # vectorised over the active points
            z0, z1, z2 = z[0, l], z[1, l], z[2, l]
            qa, a0, a1, a2 = _inv_dist(Q, qm, i, l, z0, z1, z2, eps2)
            qb, b0, b1, b2 = _inv_dist(Q, qm, i + 1, l, z0, z1, z2, eps2)
            qc, c0, c1, c2 = _inv_dist(Q, qm, i + 2, l, z0, z1, z2, eps2)
            qd, e0, e1, e2 = _inv_dist(Q, qm, i + 3, l, z0, z1, z2, eps2)
            sf[l] += (qa + qb) + (qc + qd)
            sf[B1 + l] += (a0 * qa + b0 * qb) + (c0 * qc + e0 * qd)
            sf[B2 + l] += (a1 * qa + b1 * qb) + (c1 * qc + e1 * qd)
            sf[B4 + l] += (a2 * qa + b2 * qb) + (c2 * qc + e2 * qd)
    for i in range(K4, K):
        for l in range(L):
            q, d0, d1, d2 = _inv_dist(Q, qm, i, l, z[0, l], z[1, l], z[2, l], eps2)
            s[0, l] += q
            s[1, l] += d0 * q
            s[2, l] += d1 * q
            s[4, l] += d2 * q


@nb.njit(**OPT)
def weiszfeld_block(Q, qm, nb_, tol, y, scratch):
    """Weiszfeld geometric median of each point's valid pair points (``Q, qm`` from
    :func:`mvbench.triangulation._kernels._pairs.pairs_block`), started at their centroid; a point stops after ``WEISZFELD_MAX_ITER``
    or once its (over-relaxed, × ``WEISZFELD_RELAX``) step is < ``tol`` (it is then frozen, exactly
    as in a per-point loop). Result
    ``y [3, B]`` float64 (NaN where no pair is valid; a single valid pair is its own median).

    The iteration runs in float32 (≈ 1e-4 mm resolution in the scaled frame, far below the 1e-2 mm
    tolerance; the median only enters through weights with σ = 150 mm), which doubles the SIMD
    width. Sweeps run over ``Q`` in place while more than 1/``COMPACT`` of the block is still live
    (converged points are frozen by a 0/1 live flag); then the live points are gathered into the
    front of one of the two buffers ``Qc [2, 3, K, B], qmc [2, K, B]`` (``act`` maps them back) and
    the sweeps go on there, re-compacting into the other buffer each time the live share falls to
    1/``COMPACT`` again. The compacted lanes are padded to a multiple of ``LANES`` with frozen
    copies of the first live point (``act`` −1), so those sweeps run without a scalar remainder
    (with the vectorised short sweeps of :func:`_weiszfeld_sweep`; faster with outliers, as fast
    clean: docs/internals.md). ``Q, qm`` are left
    unchanged. ``scratch``: ``(Qc, qmc, z, s, act, idx)`` with ``z [3, B]``, ``s [5, B]`` float32
    (``s[3]``: live flags; ``B`` = ``BLOCK``), ``act, idx [B]`` int64.
    """
    Qc, qmc, z, s, act, idx = scratch
    if s.shape[1] != BLOCK:
        raise ValueError("the Weiszfeld scratch must be [.., BLOCK]")
    K = qm.shape[0]
    zero, one = np.float32(0.0), np.float32(1.0)
    for c in range(3):  # centroid start
        _row_sums(Q[c], nb_, z[c])
    _row_sums(qm, nb_, s[0])
    for j in range(nb_):
        n = s[0, j]
        Y0, Y1, Y2 = z[0, j] / n, z[1, j] / n, z[2, j] / n  # before the selects (VECTORISE_NOTE)
        y[0, j] = Y0 if n > 0 else np.nan
        y[1, j] = Y1 if n > 0 else np.nan
        y[2, j] = Y2 if n > 0 else np.nan
        z[0, j], z[1, j], z[2, j] = np.float32(y[0, j]), np.float32(y[1, j]), np.float32(y[2, j])
        s[3, j] = one if n > 1 else zero  # one candidate: the centroid is the median
        act[j] = j
    lam = np.float32(WEISZFELD_RELAX)
    tol2 = np.float32(tol * tol)
    eps2 = np.float32(WEISZFELD_EPS * WEISZFELD_EPS)
    L = nb_
    n_live = 0
    for l in range(L):
        n_live += s[3, l] > 0
    Qs, qms = Q, qm  # the arrays swept: the block itself, then the compacted copies
    buf = 1
    for _ in range(WEISZFELD_MAX_ITER):
        if n_live == 0:
            break
        n_pad = (n_live + LANES - 1) // LANES * LANES
        if (
            n_live * COMPACT <= L and n_pad < L
        ):  # compact: write the converged back, gather the live to the front
            k = 0
            for l in range(L):
                if s[3, l] > 0:
                    idx[k] = l
                    act[k] = act[l]  # in place: k ≤ l
                    z[0, k], z[1, k], z[2, k] = z[0, l], z[1, l], z[2, l]
                    s[3, k] = one
                    k += 1
                elif act[l] >= 0:
                    jj = act[l]
                    y[0, jj], y[1, jj], y[2, jj] = z[0, l], z[1, l], z[2, l]
            for l in range(k, n_pad):  # padding: frozen copies of the first live point
                idx[l] = idx[0]
                z[0, l], z[1, l], z[2, l] = z[0, 0], z[1, 0], z[2, 0]
                s[3, l] = zero
            for l in range(k, L):
                act[l] = -1
            buf = 1 - buf  # gather into the other buffer (no overlap, so the loops vectorise)
            Qn, qmn = Qc[buf], qmc[buf]
            for i in range(K):
                for kk in range(n_pad):
                    src = idx[kk]
                    Qn[0, i, kk] = Qs[0, i, src]
                    Qn[1, i, kk] = Qs[1, i, src]
                    Qn[2, i, kk] = Qs[2, i, src]
                    qmn[i, kk] = qms[i, src]
            L = n_pad
            Qs, qms = Qn, qmn
        _weiszfeld_sweep(Qs, qms, z, s, K, L, eps2)
        n_live = 0
        for l in range(L):  # vectorised: y_new − y, frozen where converged
            live = s[3, l]
            r = lam * live / s[0, l]
            t0, t1, t2 = s[1, l] * r, s[2, l] * r, s[4, l] * r
            z[0, l] += t0
            z[1, l] += t1
            z[2, l] += t2
            live = one if (live > 0) & (t0 * t0 + t1 * t1 + t2 * t2 >= tol2) else zero
            s[3, l] = live
            n_live += live > 0
    for l in range(L):  # the rest (frozen since the last compaction, or at the iteration cap)
        jj = act[l]
        if jj >= 0:
            y[0, jj], y[1, jj], y[2, jj] = z[0, l], z[1, l], z[2, l]
