"""Stage 5 of the published method: each camera's weight, the median of its pairs'
``exp(−e²/σ²)``."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench.triangulation._kernels._common import OPT

EXP_MIN_ARG = -708.39  # below: exp < 2.2e-308 (subnormal) → 0


@nb.njit(**OPT)
def _exp_nonpos(a, n):
    """``a[:n] = exp(a[:n])`` in place, 0 below ``EXP_MIN_ARG`` (instead of a subnormal), NaN → NaN."""
    for j in range(n):
        x = a[j]
        a[j] = 0.0 if x < EXP_MIN_ARG else math.exp(x)


@nb.njit(**OPT)
def median_weights_block(Q, qm, y, m, pidx, nb_, s, w, scratch):
    """Per-camera weights of the published method: the median over the camera's valid pairs of
    ``exp(−e²)``, ``e`` = pair point's distance from ``y`` × ``s`` (scale/σ); 0 where unusable or
    no pair is valid. ``exp`` is monotone, so the squared distances (float32, ``E [K, B]``, +inf
    for invalid pairs) are sorted (branch-free odd-even transposition network over
    ``V [C−1, B]``) and only the middle one(s) exp'd in float64 (libm's ``exp``: a vectorised
    polynomial measured only ~1 % faster overall, so there is none). ``scratch``:
    ``(E, V, cnts, alo, ahi)`` with ``cnts [B]`` int64, ``alo, ahi [B]`` float64."""
    E, V, cnts, alo, ahi = scratch
    K, C = qm.shape[0], m.shape[0]
    s2 = np.float32(s * s)
    inf = np.float32(np.inf)
    for i in range(K):
        for j in range(nb_):
            d0 = Q[0, i, j] - np.float32(y[0, j])
            d1 = Q[1, i, j] - np.float32(y[1, j])
            d2 = Q[2, i, j] - np.float32(y[2, j])
            E[i, j] = (d0 * d0 + d1 * d1 + d2 * d2) * s2 if qm[i, j] > 0 else inf
    n = C - 1
    for c in range(C):
        r = 0
        for j in range(nb_):
            cnts[j] = 0
        for d in range(C):
            if d != c:
                k = pidx[c, d]
                for j in range(nb_):
                    V[r, j] = E[k, j]
                    cnts[j] += qm[k, j] > 0
                r += 1
        for rnd in range(n):
            for i in range(rnd % 2, n - 1, 2):
                for j in range(nb_):
                    lo, hi = V[i, j], V[i + 1, j]
                    V[i, j] = min(lo, hi)
                    V[i + 1, j] = max(lo, hi)
        n_even = 0
        for j in range(nb_):
            alo[j] = 0.0
            ahi[j] = 0.0
            n_even += cnts[j] % 2 == 0
        for r in range(n):  # the middle order statistics, selected without a gather
            for j in range(nb_):
                cnt = cnts[j]
                v = -np.float64(V[r, j])
                alo[j] = v if r == (cnt - 1) // 2 else alo[j]
                ahi[j] = v if r == cnt // 2 else ahi[j]
        _exp_nonpos(alo, nb_)
        if n_even > 0:  # an even count averages the two middle weights
            _exp_nonpos(ahi, nb_)
        for j in range(nb_):
            cnt = cnts[j]
            v = alo[j] if cnt % 2 == 1 else 0.5 * (alo[j] + ahi[j])
            w[c, j] = v if (cnt > 0) & (m[c, j] > 0) else 0.0
