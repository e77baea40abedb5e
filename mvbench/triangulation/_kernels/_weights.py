"""Stage 5 of the published method: each camera's weight, the median of its pairs'
``exp(−e²/σ²)``."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench._numba import INLINE, OPT

F32_EXP_MIN = -87.33  # below: exp < 1.2e-38 (a float32 subnormal) → 0
# (lo, 0, log₂e, shifter, ln 2 high, ln 2 low) and (shifter's bits, exponent bias, mantissa bits)
# of the branch-free exp in float32; the shifter 1.5·2²³ rounds t in t + shifter to the integer
# held in the sum's low mantissa bits; Taylor to degree 8 (truncation < 1e-9)
EXP32_F = tuple(
    np.float32(v)
    for v in (F32_EXP_MIN, 0.0, 1.4426950408889634, 12582912.0, 0.693145751953125, 1.428606765330187045e-06)
)
EXP32_I = (int(np.float32(12582912.0).view(np.int32)), 127, 23)
F32_INV_FACTORIAL = tuple(np.float32(1.0 / math.factorial(i)) for i in range(9))


@nb.njit(
    **INLINE
)  # inlined: the constants fold into the loops (a call with them as arguments measured 3× slower)
def exp_nonpos(a, out, n, Z, Zi, kf, ki, c):
    """``out[:n] = exp(a[:n])`` for float32 ``a ≤ 0`` (the constants ``kf, ki`` = ``EXP32_F, EXP32_I``
    and the Taylor coefficients ``c`` = ``F32_INV_FACTORIAL``), 0 below ``kf[0]`` (instead of a
    subnormal), NaN → NaN. ``out`` may be ``a``; scratch ``Z [≥ n]`` float32 and ``Zi`` its int32
    view (``Z`` may be ``a`` when ``out`` is not).

    Branch-free, so the loops vectorise (libm's ``exp`` is a call per element): ``exp(x) = 2ᵏ·exp(r)``, ``k`` = ``x·log₂e`` rounded by the shifter,
    ``r = x − k·ln 2`` (``|r| ≤ ln 2 / 2``, two-part ln 2), ``exp(r)`` by its Taylor polynomial,
    ``2ᵏ`` assembled from its bits (``k`` read off the shifted float's bits). Within 2.5e-7
    relative of libm's float64 exp (tested)."""
    lo, zero, log2e, sh, ln2_hi, ln2_lo = kf
    sh_bits, bias, n_mant = ki
    for j in range(n):
        x = a[j]
        xc = min(max(x, lo), zero)
        z = xc * log2e + sh
        k = z - sh
        r = (xc - k * ln2_hi) - k * ln2_lo
        p = c[len(c) - 1]
        for i in range(len(c) - 2, -1, -1):  # constant trip count: unrolled
            p = p * r + c[i]
        out[j] = (p if x >= lo else zero) if x == x else x
        Z[j] = z
    for j in range(n):  # 2ᵏ: the exponent field k + bias (k ≥ the smallest normal exponent above lo)
        Zi[j] = (Zi[j] - sh_bits + bias) << n_mant
    for j in range(n):
        out[j] *= Z[j]


@nb.njit(**INLINE)
def _exp32(a, n, Z):
    """:func:`exp_nonpos` of ``a[:n]`` (float32) in place (scratch ``Z [≥ n]`` float32)."""
    exp_nonpos(a, a, n, Z, Z.view(np.int32), EXP32_F, EXP32_I, F32_INV_FACTORIAL)


@nb.njit(**INLINE)
def _ce(a, b):
    """A compare-exchange of a sorting network: ``(min, max)``."""
    return min(a, b), max(a, b)


@nb.njit(**OPT)
def _lower_four_of_seven(E, k, nb_, cnts, alo, ahi):
    """The middle order statistics of rows ``k [7]`` of ``E`` (``cnts [B]`` float32 of them finite,
    at the front after sorting) into ``alo, ahi`` (as in :func:`median_weights_block`), with the
    7 values of a point in registers: Knuth's optimal 16-comparator network for 7 inputs (the
    compiler drops the comparators that feed only the upper three outputs: with ≤ 7 values the
    middle ones are among the lower four), vectorised over the points. A camera with fewer than 7
    pairs (fewer than 8 cameras) has rows of +inf (``E``'s last row) in the spare slots, which
    sort to the end as the invalid pairs do. Returns the number of points with an even count."""
    k0, k1, k2, k3, k4, k5, k6 = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    n_even = 0
    for j in range(nb_):
        v0, v1, v2, v3, v4, v5, v6 = E[k0, j], E[k1, j], E[k2, j], E[k3, j], E[k4, j], E[k5, j], E[k6, j]
        v0, v6 = _ce(v0, v6)
        v2, v3 = _ce(v2, v3)
        v4, v5 = _ce(v4, v5)
        v0, v2 = _ce(v0, v2)
        v1, v4 = _ce(v1, v4)
        v3, v6 = _ce(v3, v6)
        v0, v1 = _ce(v0, v1)
        v2, v5 = _ce(v2, v5)
        v3, v4 = _ce(v3, v4)
        v1, v2 = _ce(v1, v2)
        v4, v6 = _ce(v4, v6)
        v2, v3 = _ce(v2, v3)
        v4, v5 = _ce(v4, v5)
        v1, v2 = _ce(v1, v2)
        v3, v4 = _ce(v3, v4)
        cnt = cnts[j]  # 0 … 7: the lower middle is sorted[(cnt − 1) // 2], the upper sorted[cnt // 2]
        lo = v0 if cnt < 3 else (v1 if cnt < 5 else (v2 if cnt < 7 else v3))
        hi = v0 if cnt < 2 else (v1 if cnt < 4 else (v2 if cnt < 6 else v3))
        nlo, nhi = -lo, -hi  # computed before the selects (see VECTORISE_NOTE)
        alo[j] = nlo if cnt > 0 else np.float32(0.0)
        ahi[j] = nhi if cnt > 0 else np.float32(0.0)
        n_even += (cnt == 2) | (cnt == 4) | (cnt == 6) | (cnt == 0)
    return n_even


@nb.njit(**INLINE)
def _camera_pairs(qm, pidx, c, nb_, kr, cf):
    """Camera ``c``'s pair rows ``kr[:C − 1]`` (``pidx``) and, per point, how many of them are
    valid (``cf [B]`` float32, from ``qm``)."""
    r = 0
    for j in range(nb_):
        cf[j] = 0.0
    for d in range(pidx.shape[0]):
        if d != c:
            k = pidx[c, d]
            kr[r] = k
            for j in range(nb_):
                cf[j] += np.float32(1.0) if qm[k, j] > 0 else np.float32(0.0)
            r += 1


@nb.njit(**INLINE)
def _middle_weights(alo, ahi, cnts, mc, n_even, nb_, wc, Z):
    """One camera's weights ``wc [B]`` from the negated middle squared distances ``alo, ahi`` and
    the pair counts ``cnts``: ``exp`` of the middle one (odd count) or the mean of the two middle
    ``exp``'s (even count: ``ahi`` is only exp'd when the block has one), 0 where no pair is valid
    or the detection is unusable (``mc [B]``); scratch ``Z [B]``."""
    _exp32(alo, nb_, Z)
    if n_even > 0:  # an even count averages the two middle weights
        _exp32(ahi, nb_, Z)
    for j in range(nb_):
        cnt = cnts[j]
        mean = np.float32(0.5) * (alo[j] + ahi[j])
        v = np.float64(alo[j] if cnt % 2 == 1 else mean)
        wc[j] = v if (cnt > 0) & (mc[j] > 0) else 0.0


@nb.njit(**OPT)
def median_weights_block(Q, qm, y, m, pidx, nb_, s, w, scratch):
    """Per-camera weights of the published method: the median over the camera's valid pairs of
    ``exp(−e²)``, ``e`` = pair point's distance from ``y`` × ``s`` (scale/σ); 0 where unusable or
    no pair is valid. ``exp`` is monotone, so the squared distances (float32, ``E [K, B]``, +inf
    for invalid pairs) are sorted (branch-free odd-even transposition network over
    ``V [C−1, B]``; up to 8 cameras a network in registers instead, :func:`_lower_four_of_seven`)
    and only the middle one(s) exp'd (:func:`exp_nonpos`), in float32 like its argument (the
    squared distance is a float32 of float32 pair points, so a float64 exp added no accuracy and
    cost 8 → 3 ns a weight on AVX2; the weights differ from a float64 exp by < 2.5e-7 relative).
    A weight below 1.2e-38 (the camera's median pair > 9.3 σ, 1.4 m at σ = 150 mm, from the
    median) is 0. ``scratch``: ``(E, V, alo, ahi, cf, kr, Z)`` with ``E [K + 1, B]`` float32,
    ``alo, ahi, Z [B]`` float32, ``cf [B]`` float32 (pair counts), ``kr [max(C − 1, 7)]`` int64 (a
    camera's pair rows)."""
    E, V, alo, ahi, cf, kr, Z = scratch
    K, C = qm.shape[0], m.shape[0]
    s2 = np.float32(s * s)
    inf = np.float32(np.inf)
    for i in range(K):
        for j in range(nb_):
            d0 = Q[0, i, j] - np.float32(y[0, j])
            d1 = Q[1, i, j] - np.float32(y[1, j])
            d2 = Q[2, i, j] - np.float32(y[2, j])
            e = (d0 * d0 + d1 * d1 + d2 * d2) * s2
            E[i, j] = e if qm[i, j] > 0 else inf
    n = C - 1
    if C <= 8:  # the 7-input network in registers (+inf rows in the spare slots)
        for j in range(nb_):
            E[K, j] = inf
        for c in range(C):
            _camera_pairs(qm, pidx, c, nb_, kr, cf)
            for r in range(n, 7):
                kr[r] = K
            n_even = _lower_four_of_seven(E, kr, nb_, cf, alo, ahi)
            _middle_weights(alo, ahi, cf, m[c], n_even, nb_, w[c], Z)
        return
    for c in range(C):
        _camera_pairs(qm, pidx, c, nb_, kr, cf)
        for r in range(n):
            for j in range(nb_):
                V[r, j] = E[kr[r], j]
        for rnd in range(n):
            for i in range(rnd % 2, n - 1, 2):
                for j in range(nb_):
                    lo, hi = V[i, j], V[i + 1, j]
                    V[i, j] = min(lo, hi)
                    V[i + 1, j] = max(lo, hi)
        n_even = 0
        for j in range(nb_):
            alo[j] = np.float32(0.0)
            ahi[j] = np.float32(0.0)
            n_even += cf[j] % 2 == 0
        for r in range(n):  # the middle order statistics, selected without a gather
            for j in range(nb_):
                cnt = cf[j]
                v = -V[r, j]
                alo[j] = v if r == (cnt - 1) // 2 else alo[j]
                ahi[j] = v if r == cnt // 2 else ahi[j]
        _middle_weights(alo, ahi, cf, m[c], n_even, nb_, w[c], Z)
