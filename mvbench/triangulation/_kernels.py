"""Compiled kernels (numba) of the whole triangulation: undistortion, DLT, published method, refinement.

One ``prange`` loop over tasks of ``TASK_BLOCKS`` blocks of ``BLOCK`` points (scratch allocated once
per task); inside a block every stage is a loop over the block's points on ``[..., BLOCK]`` scratch
arrays, branch-free where it matters so LLVM vectorises it across points (each point's own
arithmetic keeps the order of a per-point loop): gate → undistort (full OpenCV model: 2 fixed-point
+ 2 Newton steps, scalar fallback where not converged) → per-camera normal equations → (robust) all
pair DLTs → Weiszfeld geometric median → median pair weight per camera → weighted DLT → (refine)
pixel re-weighting rounds → NaN/weights/confidence. Everything is float64 except what only feeds
the σ = 150 mm pair weights: the stored pair points, the Weiszfeld iteration and the pair
distances (float32, twice the SIMD width). ``fastmath=False`` and ``error_model='numpy'`` (IEEE
division, no Python exceptions) everywhere but the Weiszfeld sweep (:func:`_weiszfeld_sweep`). The
kernels are cached on disk (``cache=True``): only the first run on a machine pays the compile
(~10–15 s). All numba code lives in this one file on purpose: numba's cache only notices edits to
the file that defines the cached function.

The DLT is the *homogeneous* one of the lab's code and aniposelib: the smallest eigenvector of the
weighted 4×4 normal matrix of the rows ``w·(x·P₃ − P₁)``, ``w·(y·P₃ − P₂)`` of ``P = [R | t]``
(world mm) acting on ``[X; 1]``. It is solved in the rig's centred, scaled frame
(:func:`mvbench.triangulation._linear.scaled_frame`) as the equivalent generalised problem: each
camera contributes the six unique entries of its 3×3 normal matrix, a 3-vector and ``|b|²``; a set
of cameras is solved by summing them with weights ``w²`` (normalised by the largest weight, so tiny
weights cannot underflow), a closed-form adjugate solve (the inhomogeneous least squares, NaN when
``det / trace³ < 1e-12``: fewer than two cameras, parallel rays) and Newton steps on the secular
equation from there (:func:`_homogeneous`; a scalar fallback where they do not settle); a pair's
point (only an input of the σ = 150 mm weights) by float32 inverse iteration on its correction
instead (:func:`_pair_homogeneous`).

Published method (DESIGN §6), per point: every pair of usable cameras whose two-view system is
regular gives a point; Weiszfeld's geometric median of those points starts at their centroid and
stops after 100 iterations or once a step is < 1e-2 mm (distances floored at 1e-12 scaled units;
steps over-relaxed by ``WEISZFELD_RELAX`` = 1.5, which converges to the same median in ~30 % fewer
iterations); a pair's weight is ``exp(−e²/σ²)`` with ``e`` its distance (mm) from the median; a
camera's weight is the median of its valid pairs' weights (mean of the middle two for an even
count, 0 if none).
"""
from __future__ import annotations

import math
import os

# OpenMP threads that spin while idle steal the cores from the busy ones on a shared machine
# (measured: 2 spinning threads slower than 1 under load); must be set before numba loads OpenMP
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from pathlib import Path  # noqa: E402

from mvbench import lens  # noqa: E402
from mvbench.triangulation._numba_cache import refresh_if_sources_changed  # noqa: E402

# numba's cache only notices edits to a cached function's own file: recompile all when any changed
refresh_if_sources_changed([Path(lens.__file__), Path(__file__)],
                           Path(__file__).parent / "__pycache__" / "kernels.sources.sha256")

_OPT = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")
BLOCK = 128  # points per block: the [.., BLOCK] working arrays of a block stay in cache
TASK_BLOCKS = 2  # blocks per prange task
DET_RTOL = 1e-12
WEISZFELD_MAX_ITER = 100
WEISZFELD_TOL_MM = 1e-2
WEISZFELD_EPS = 1e-12
WEISZFELD_RELAX = 1.5  # over-relaxed Weiszfeld steps (1 ≤ λ < 2 keeps the descent; ~30 % fewer iterations here)
COMPACT = 4  # compact the Weiszfeld lanes once ≤ 1/COMPACT of them are still live
NEWTON_MAX_ITER = 20
NEWTON_TOL = 1e-10  # |step| below this: the next error would be ~1e-20 (quadratic convergence)
BLOCK_NEWTON_TOL = 1e-8  # a last step below this leaves an error ~K·1e-16 (K ≈ |D''/2D'| < 1)
FIXED_POINT_MAX_ITER = 200  # fallback where Newton does not converge
FIXED_POINT_TOL = 1e-14
MIN_REFINE_WEIGHT = 1e-3
HOMOG_STEPS = 2  # Newton steps of the homogeneous DLT (unrolled in _homogeneous; 3 measured several times slower: the loop over points stops vectorising)
PAIR_INVERSE_STEPS = 4  # inverse-iteration steps of a pair's point (float32, only feeds the σ = 150 mm weights)
PAIR_TOL = 1e-5  # scaled units (~0.03 mm on a 3 m rig): the estimated error a pair's point may keep
PAIR_STEP_TOL = 1e-4  # the slow path's last Newton step for a pair (scaled units; the error after it ≤ ~3e-3 mm, measured)
HOMOG_SLOW_STEPS = 40  # the scalar continuation of the points whose unrolled steps did not settle
HOMOG_STEP_TOL = 1e-7  # scaled-frame units (~3e-4 mm on a 3 m rig): the last Newton step of the homogeneous DLT

MODE_WEIGHTED, MODE_ROBUST, MODE_REFINE = 0, 1, 2


# ---- lens ------------------------------------------------------------------------------------

# the one lens model (mvbench.lens), compiled from its source
_fp_step = nb.njit(**_OPT)(lens.undistort_fixed_point_step)
_newton_step = nb.njit(**_OPT)(lens.undistort_newton_step)
_distort = nb.njit(**_OPT)(lens.distort_xy)
_from_pixels = nb.njit(**_OPT)(lens.from_pixels)
_to_pixels = nb.njit(**_OPT)(lens.to_pixels)


@nb.njit(**_OPT)
def undistort1(x0, y0, k1, k2, p1, p2, k3, k4, k5, k6):
    """Invert the OpenCV distortion ``k1 … k6`` at one distorted normalised point ``(x0, y0)``.

    Two fixed-point steps (OpenCV's iteration) then Newton with the analytic 2×2 Jacobian until a
    step is < 1e-10; if Newton does not converge (or leaves the finite range) the plain fixed-point
    iteration is run instead, to 1e-14 or 200 steps. Returns ``(x, y)`` (NaN in → NaN out).
    """
    x, y = _fp_step(x0, y0, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
    x, y = _fp_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
    for _ in range(NEWTON_MAX_ITER):
        x, y, s2 = _newton_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
        if s2 < NEWTON_TOL * NEWTON_TOL:
            return x, y
        if not (math.isfinite(x) and math.isfinite(y)):
            break
    if not (math.isfinite(x0) and math.isfinite(y0)):
        return x0, y0
    x, y = x0, y0  # fallback: the fixed-point iteration run to convergence
    for _ in range(FIXED_POINT_MAX_ITER):
        xn, yn = _fp_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
        step = max(abs(xn - x), abs(yn - y))
        x, y = xn, yn
        if step < FIXED_POINT_TOL:
            break
    return x, y


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _undistort_loop(U, V, xs, ys, res, fx, fy, cx, cy, sk, k1, k2, p1, p2, k3, k4, k5, k6, rational):
    """The loop of :func:`_undistort_block`, inlined there with a constant ``rational``."""
    for j in range(U.size):
        x0, y0 = _from_pixels(U[j], V[j], fx, fy, cx, cy, sk)
        x, y = _fp_step(x0, y0, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
        x, y = _fp_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
        x, y, s2 = _newton_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
        x, y, s2 = _newton_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
        xs[j] = x
        ys[j] = y
        res[j] = s2


@nb.njit(**_OPT)
def _undistort_block(U, V, xs, ys, res, fx, fy, cx, cy, sk, k1, k2, p1, p2, k3, k4, k5, k6):
    """Undistort pixels ``U, V`` ``[n]`` of one camera with a fixed 2 fixed-point + 2 Newton steps
    (a branch-free loop the compiler vectorises) into ``xs, ys``; ``res`` gets the last step², which
    the caller checks against ``BLOCK_NEWTON_TOL²`` (falling back to :func:`undistort1` where it
    fails: ~1 % of detections at k1 ≈ −0.3). The usual 5-term model (k4 = k5 = k6 = 0) runs a
    loop compiled without the rational terms."""
    if k4 == 0.0 and k5 == 0.0 and k6 == 0.0:
        _undistort_loop(U, V, xs, ys, res, fx, fy, cx, cy, sk, k1, k2, p1, p2, k3, k4, k5, k6, False)
    else:
        _undistort_loop(U, V, xs, ys, res, fx, fy, cx, cy, sk, k1, k2, p1, p2, k3, k4, k5, k6, True)


LN2_HI = 6.93147180369123816490e-01  # fdlibm's split of ln 2
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e+00
EXP_MIN_ARG = -708.39  # below: exp < 2.2e-308 (subnormal) → returned as 0


@nb.njit(**_OPT)
def _exp_nonpos(a, out, bits, n):
    """``out[:n] = exp(a[:n])`` for ``a ≤ 0`` in a loop the compiler vectorises (libm's ``exp`` is a
    scalar call): ``2^−k · exp(r)``, ``k = round(−a/ln 2)``, ``|r| ≤ ln2/2``, degree-13 Taylor
    polynomial; within ~1 ulp of ``math.exp``; ``a < −708.39`` → 0 (instead of a subnormal),
    NaN → NaN. ``bits`` ``[≥ n]`` int64 scratch."""
    for j in range(n):
        xc = min(max(a[j], EXP_MIN_ARG), 0.0)
        ki = np.int64(0.5 - xc * INV_LN2)  # round(−xc / ln 2) ≥ 0
        kf = -np.float64(ki)
        r = (xc - kf * LN2_HI) - kf * LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        out[j] = p
        bits[j] = (1023 - ki) << 52  # the float64 2^−k
    scale = bits.view(np.float64)
    for j in range(n):
        x = a[j]
        out[j] = out[j] * scale[j] if x >= EXP_MIN_ARG else (0.0 if x < EXP_MIN_ARG else x)


F32_EXP_MIN = -87.33  # below: exp < 1.2e-38 (float32 subnormal) → returned as 0
LN2_HI_F32 = 0.693145751953125  # ln 2 split for float32 (8 trailing zero bits in the high part)
LN2_LO_F32 = 1.428606765330187e-06


@nb.njit(**_OPT)
def _exp_nonpos32(a, out, bits, n):
    """float32 ``out[:n] = exp(a[:n])`` for ``a ≤ 0``, vectorised like :func:`_exp_nonpos`:
    ``2^−k · exp(r)``, ``|r| ≤ ln2/2``, degree-7 Taylor polynomial (truncation 5e-9, within ~2 ulp
    of float32); ``a < −87.33`` → 0, NaN → NaN. ``bits`` ``[≥ n]`` int32 scratch."""
    lo, zero, inv_ln2 = np.float32(F32_EXP_MIN), np.float32(0.0), np.float32(INV_LN2)
    hi_, lo_ = np.float32(LN2_HI_F32), np.float32(LN2_LO_F32)
    c7, c6, c5, c4 = np.float32(1.0 / 5040.0), np.float32(1.0 / 720.0), np.float32(1.0 / 120.0), np.float32(1.0 / 24.0)
    c3, c2, one = np.float32(1.0 / 6.0), np.float32(0.5), np.float32(1.0)
    for j in range(n):
        xc = min(max(a[j], lo), zero)
        ki = np.int32(np.float32(0.5) - xc * inv_ln2)  # round(−xc / ln 2) ∈ [0, 126]
        kf = -np.float32(ki)
        r = (xc - kf * hi_) - kf * lo_
        p = c7 * r + c6
        p = p * r + c5
        p = p * r + c4
        p = p * r + c3
        p = p * r + c2
        p = p * r + one
        p = p * r + one
        out[j] = p
        bits[j] = (np.int32(127) - ki) << np.int32(23)  # the float32 2^−k
    scale = bits.view(np.float32)
    for j in range(n):
        x = a[j]
        out[j] = out[j] * scale[j] if x >= lo else (zero if x < lo else x)


# ---- block stages: arrays [..., B] over the points of one block, loops vectorised over points ---

@nb.njit(**_OPT)
def _normal_block(xs, ys, m, R, ts, nb_, G):
    """Each camera's normal equations ``G [C, 10, B]`` (6 unique matrix entries, the right-hand
    side, then ``|b|²``, which the homogeneous solve needs) from undistorted ``xs, ys [C, B]``; rows ``a·X' = b`` with ``a = x·R₃ − R₁``,
    ``b = t₁ − x·t₃`` (and ``y`` with ``R₂, t₂``); exact zeros where ``m`` (usable) is 0."""
    for c in range(G.shape[0]):
        r00, r01, r02, r10, r11, r12 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2], R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22, t0, t1, t2 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2], ts[c, 0], ts[c, 1], ts[c, 2]
        for j in range(nb_):
            ok = m[c, j] > 0
            x = xs[c, j] if ok else 0.0
            y = ys[c, j] if ok else 0.0
            a0, a1, a2 = x * r20 - r00, x * r21 - r01, x * r22 - r02
            c0, c1, c2 = y * r20 - r10, y * r21 - r11, y * r22 - r12
            b1, b2 = t0 - x * t2, t1 - y * t2
            G[c, 0, j] = (a0 * a0 + c0 * c0) if ok else 0.0
            G[c, 1, j] = (a0 * a1 + c0 * c1) if ok else 0.0
            G[c, 2, j] = (a0 * a2 + c0 * c2) if ok else 0.0
            G[c, 3, j] = (a1 * a1 + c1 * c1) if ok else 0.0
            G[c, 4, j] = (a1 * a2 + c1 * c2) if ok else 0.0
            G[c, 5, j] = (a2 * a2 + c2 * c2) if ok else 0.0
            G[c, 6, j] = (a0 * b1 + c0 * b2) if ok else 0.0
            G[c, 7, j] = (a1 * b1 + c1 * b2) if ok else 0.0
            G[c, 8, j] = (a2 * b1 + c2 * b2) if ok else 0.0
            G[c, 9, j] = (b1 * b1 + b2 * b2) if ok else 0.0


@nb.njit(**_OPT)
def _sym3(A, B, Cc, D, E, F, g0, g1, g2):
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
    return ((A00 * g0 + A01 * g1 + A02 * g2) * idet, (A01 * g0 + A11 * g1 + A12 * g2) * idet,
            (A02 * g0 + A12 * g1 + A22 * g2) * idet, det > DET_RTOL * tr * tr * tr)


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _homog_step(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2, good):
    """One Newton step of :func:`_homogeneous`: ``(X0, X1, X2, good, |step|²)``."""
    Q = (X0 * (A * X0 + B * X1 + Cc * X2) + X1 * (B * X0 + D * X1 + E * X2) + X2 * (Cc * X0 + E * X1 + F * X2)
         - 2.0 * (g0 * X0 + g1 * X1 + g2 * X2) + q0)
    w0, w1, w2 = c0 + s * X0, c1 + s * X1, c2 + s * X2
    # the shifted system (H − μs²I)Y = g + μs·c with μ = Q/Dn, multiplied through by Dn: the
    # same Y and positive definiteness with one division (the solve's) instead of two
    Dn = 1.0 + w0 * w0 + w1 * w1 + w2 * w2
    Qp = max(Q, 0.0)
    sh = Qp * s * s
    a, b, cc, d, e, f = Dn * A - sh, Dn * B, Dn * Cc, Dn * D - sh, Dn * E, Dn * F - sh
    pd = (a > 0) & (a * d - b * b > 0) & (a * (d * f - e * e) - b * (b * f - e * cc) + cc * (b * e - d * cc) > 0)
    Qs = Qp * s
    Y0, Y1, Y2, ok = _sym3(a, b, cc, d, e, f, Dn * g0 + Qs * c0, Dn * g1 + Qs * c1, Dn * g2 + Qs * c2)
    ok = ok & pd & (abs(Y0) < np.inf) & (abs(Y1) < np.inf) & (abs(Y2) < np.inf)
    step2 = (Y0 - X0) * (Y0 - X0) + (Y1 - X1) * (Y1 - X1) + (Y2 - X2) * (Y2 - X2)
    return (Y0 if ok else X0), (Y1 if ok else X1), (Y2 if ok else X2), good & ok, step2


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _pair_homogeneous(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2, reg):
    """The homogeneous DLT of a pair's point (:func:`_homogeneous`, ``pair``): inverse iteration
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


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _homogeneous(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, homog, pair):
    """The homogeneous DLT of one point from its weighted sums (scaled frame):
    ``(X0, X1, X2, regular, converged)``.

    The homogeneous DLT (the lab's code, aniposelib) takes the smallest eigenvector ``v`` of the
    weighted 4×4 normal matrix of the rows acting on ``[X; 1]`` in *world mm*, i.e. it minimises
    the Rayleigh quotient ``Q(X')/D(X')`` with ``Q = X'ᵀHX' − 2gᵀX' + q0`` the inhomogeneous
    objective in the scaled frame (``H`` = ``[[A B C] [B D E] [C E F]]``) and
    ``D = 1 + |c + s·X'|²`` (world ``X = c + s·X'``, mm; the rows differ from the world rows by the
    uniform factor ``s``, which leaves the eigenvector alone). Its stationarity condition is
    ``(H − μs²I)X' = g + μsc`` with ``μ = Q/D``; Newton's method on that secular equation in ``μ``
    is ``μ ← Q(X')/D(X')`` then the shifted 3×3 solve, started from the inhomogeneous solution
    (``μ = 0``; ``HOMOG_STEPS`` steps, unrolled so the loops over points stay vectorised; a
    ``pair``'s point, which only enters the σ = 150 mm weights: :func:`_pair_homogeneous`;
    ``homog`` False: the inhomogeneous solve). The secular function is concave and
    decreasing below its pole (``H − μs²I`` positive definite), so once a step lands there the
    iterates fall monotonically and quadratically onto the smallest root — the smallest
    eigenvector. ``converged``: every shifted matrix was positive definite and the last step was
    < ``HOMOG_STEP_TOL`` (scaled units; the error left after it is ~its square); where it is False (two-view systems with a gross outlier, whose
    eigenvector lies far away) the caller goes on
    (:func:`_homogeneous_slow`). ``regular``: the unshifted system's test (:func:`_sym3`)."""
    X0, X1, X2, reg = _sym3(A, B, Cc, D, E, F, g0, g1, g2)
    if not homog:
        return X0, X1, X2, reg, True
    if pair:
        return _pair_homogeneous(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2, reg)
    good = True
    st = 0.0
    for _ in range(HOMOG_STEPS):  # constant trip counts: fully unrolled
        X0, X1, X2, good, st = _homog_step(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2, good)
    return X0, X1, X2, reg, good & (st < HOMOG_STEP_TOL * HOMOG_STEP_TOL)


@nb.njit(**_OPT)
def _jacobi_min_eigvec4(M, V):
    """Cyclic Jacobi on the symmetric 4×4 ``M`` (destroyed): ``V`` gets the eigenvectors (columns);
    returns the column of the smallest eigenvalue. Rotations until the off-diagonal mass is
    < 1e-30 of the total (≤ 15 sweeps; a 4×4 takes ~5). No allocation, no LAPACK call: this is
    the fallback of :func:`_homogeneous`, called for a few % of two-view systems."""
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


@nb.njit(**_OPT)
def _homogeneous_exact(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, M, V):
    """The homogeneous DLT by a symmetric eigensolver (:func:`_jacobi_min_eigvec4`) of the
    world-frame 4×4 matrix ``T⁻ᵀ M' T⁻¹`` (``M'`` the scaled-frame one, ``T = [[sI, c], [0, 1]]``),
    normalised by its largest diagonal entry; returns the scaled-frame point (NaN where the
    eigenvector's last entry is 0). Scratch ``M, V [4, 4]``. The rare fallback of
    :func:`_homogeneous`."""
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
    k = _jacobi_min_eigvec4(M, V)
    v3 = V[3, k]
    if v3 == 0.0:
        return np.nan, np.nan, np.nan
    return (V[0, k] / v3 - c0) / s, (V[1, k] / v3 - c1) / s, (V[2, k] / v3 - c2) / s


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _rayleigh(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2):
    """``μ = Q(X')/D(X')`` of :func:`_homogeneous` (clamped at 0)."""
    Q = (X0 * (A * X0 + B * X1 + Cc * X2) + X1 * (B * X0 + D * X1 + E * X2) + X2 * (Cc * X0 + E * X1 + F * X2)
         - 2.0 * (g0 * X0 + g1 * X1 + g2 * X2) + q0)
    w0, w1, w2 = c0 + s * X0, c1 + s * X1, c2 + s * X2
    return max(Q, 0.0) / (1.0 + w0 * w0 + w1 * w1 + w2 * w2)


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _shifted_solve(A, B, Cc, D, E, F, g0, g1, g2, c0, c1, c2, s, mu):
    """``X'(μ)`` of :func:`_homogeneous` and whether ``H − μs²I`` is positive definite."""
    sh = mu * s * s
    a, d, f = A - sh, D - sh, F - sh
    pd = (a > 0) & (a * d - B * B > 0) & (a * (d * f - E * E) - B * (B * f - E * Cc) + Cc * (B * E - d * Cc) > 0)
    Y0, Y1, Y2, ok = _sym3(a, B, Cc, d, E, f, g0 + mu * s * c0, g1 + mu * s * c1, g2 + mu * s * c2)
    ok = ok & pd & (abs(Y0) < np.inf) & (abs(Y1) < np.inf) & (abs(Y2) < np.inf)
    return Y0, Y1, Y2, ok


@nb.njit(**_OPT)
def _homogeneous_slow(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, M, V, tol=HOMOG_STEP_TOL, S0=np.nan,
                      S1=np.nan, S2=np.nan):
    """Where the unrolled steps of :func:`_homogeneous` did not settle: safeguarded Newton on the
    secular equation, then the 4×4 eigensolver (:func:`_homogeneous_exact`) if that has not
    converged after ``HOMOG_SLOW_STEPS``. The secular function is concave and decreasing below the
    pole, ``μ = Q/D`` of any point is ≥ the root ``μ*``, and ``μ < μ*`` exactly where ``Q/D > μ``
    at ``X'(μ)``; so a Newton step that lands beyond the pole (``H − μs²I`` not positive definite)
    is halved back towards the largest ``μ`` known to lie left of the root (which holds from any
    start: a finite ``S`` is started from instead of the inhomogeneous solution, e.g. a pair's
    inverse-iteration estimate). Returns the point."""
    X0, X1, X2, reg = _sym3(A, B, Cc, D, E, F, g0, g1, g2)
    if math.isfinite(S0) and math.isfinite(S1) and math.isfinite(S2):
        X0, X1, X2 = S0, S1, S2
    lo = 0.0  # ψ(0) ≥ 0: left of (or at) the root
    mu = _rayleigh(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2)
    tol2 = tol * tol  # HOMOG_STEP_TOL; PAIR_STEP_TOL for a pair's point
    for _ in range(HOMOG_SLOW_STEPS):
        Y0, Y1, Y2, ok = _shifted_solve(A, B, Cc, D, E, F, g0, g1, g2, c0, c1, c2, s, mu)
        if not ok:
            mu = 0.5 * (lo + mu)  # beyond the pole: back towards the left bracket
            continue
        st = (Y0 - X0) * (Y0 - X0) + (Y1 - X1) * (Y1 - X1) + (Y2 - X2) * (Y2 - X2)
        X0, X1, X2 = Y0, Y1, Y2
        nxt = _rayleigh(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, X0, X1, X2)
        if nxt > mu:
            lo = mu  # left of the root
        elif st < tol2:
            return X0, X1, X2
        mu = nxt
    return _homogeneous_exact(A, B, Cc, D, E, F, g0, g1, g2, q0, c0, c1, c2, s, M, V)


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _solve_loop(S, nb_, X, slow_out, c0, c1, c2, scale, homog):
    """The solve loop of :func:`_solve_block`, inlined there with a constant ``homog`` (as
    :func:`_pairs_loop`); ``slow_out [B]`` 1 where the slow path must finish; returns their count."""
    n_slow = 0
    for j in range(nb_):
        X0, X1, X2, reg, conv = _homogeneous(S[0, j], S[1, j], S[2, j], S[3, j], S[4, j], S[5, j], S[6, j], S[7, j],
                                             S[8, j], S[9, j], c0, c1, c2, scale, homog, False)
        X[0, j] = X0 if reg else np.nan
        X[1, j] = X1 if reg else np.nan
        X[2, j] = X2 if reg else np.nan
        slow = reg & ~conv
        slow_out[j] = 1.0 if slow else 0.0
        n_slow += slow
    return n_slow


@nb.njit(**_OPT)
def _solve_block(G, w, m, nb_, X, S, wmax, center, scale, hiters, M4, normalise=True):
    """Weighted DLT of every point of the block: rows × w (normal matrix × w², weights normalised by
    the largest usable one, so tiny weights cannot underflow; ``normalise=False`` skips that for
    weights known to be ≥ 1e-38 or 0), homogeneous where ``hiters > 0``
    (:func:`_homogeneous`; 0: inhomogeneous); ``X [3, B]`` scaled frame, NaN where singular or no
    weight > 0. Scratch ``S [10, B]`` (the weighted sums), ``wmax [B]``; every loop runs over the
    points."""
    C = G.shape[0]
    for j in range(nb_):
        wmax[j] = 0.0 if normalise else 1.0
    if normalise:
        for c in range(C):
            for j in range(nb_):
                q = w[c, j] if m[c, j] > 0 else 0.0
                wmax[j] = max(wmax[j], q)
        for j in range(nb_):
            wmax[j] = 1.0 / wmax[j] if wmax[j] > 0 else 0.0
    for k in range(10):
        for j in range(nb_):
            S[k, j] = 0.0
    for c in range(C):
        for j in range(nb_):
            q = (w[c, j] * wmax[j]) if m[c, j] > 0 else 0.0
            q *= q
            S[0, j] += q * G[c, 0, j]
            S[1, j] += q * G[c, 1, j]
            S[2, j] += q * G[c, 2, j]
            S[3, j] += q * G[c, 3, j]
            S[4, j] += q * G[c, 4, j]
            S[5, j] += q * G[c, 5, j]
            S[6, j] += q * G[c, 6, j]
            S[7, j] += q * G[c, 7, j]
            S[8, j] += q * G[c, 8, j]
            S[9, j] += q * G[c, 9, j]
    c0, c1, c2 = center[0], center[1], center[2]
    if hiters > 0:
        n_slow = _solve_loop(S, nb_, X, wmax, c0, c1, c2, scale, True)
    else:
        n_slow = _solve_loop(S, nb_, X, wmax, c0, c1, c2, scale, False)
    if n_slow > 0:
        for j in range(nb_):
            if wmax[j] > 0:
                X[0, j], X[1, j], X[2, j] = _homogeneous_slow(S[0, j], S[1, j], S[2, j], S[3, j], S[4, j], S[5, j],
                                                               S[6, j], S[7, j], S[8, j], S[9, j], c0, c1, c2, scale,
                                                               M4[0], M4[1])


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _pairs_loop(G, m, a, b, i, nb_, Q, qm, c0, c1, c2, scale, homog):
    """The loop over the points of :func:`_pairs_block` for pair ``i = (a, b)``, inlined there with a
    constant ``homog`` (with a run-time flag the compiler keeps both solves in one loop body);
    returns the number of points left to the slow path."""
    n_slow = 0
    for j in range(nb_):
        X0, X1, X2, reg, conv = _homogeneous(
            G[a, 0, j] + G[b, 0, j], G[a, 1, j] + G[b, 1, j], G[a, 2, j] + G[b, 2, j], G[a, 3, j] + G[b, 3, j],
            G[a, 4, j] + G[b, 4, j], G[a, 5, j] + G[b, 5, j], G[a, 6, j] + G[b, 6, j], G[a, 7, j] + G[b, 7, j],
            G[a, 8, j] + G[b, 8, j], G[a, 9, j] + G[b, 9, j], c0, c1, c2, scale, homog, True)
        ok = reg & (m[a, j] > 0) & (m[b, j] > 0) & (abs(X0) < np.inf) & (abs(X1) < np.inf) & (abs(X2) < np.inf)
        Q[0, i, j] = np.float32(X0) if ok else np.float32(0.0)
        Q[1, i, j] = np.float32(X1) if ok else np.float32(0.0)
        Q[2, i, j] = np.float32(X2) if ok else np.float32(0.0)
        slow = ok & ~conv
        qm[i, j] = np.float32(2.0) if slow else (np.float32(1.0) if ok else np.float32(0.0))
        n_slow += slow
    return n_slow


@nb.njit(**_OPT)
def _pairs_block(G, m, pa, pb, nb_, Q, qm, center, scale, hiters, M4):
    """Two-view DLT of every pair ``(pa[i], pb[i])`` (homogeneous where ``hiters > 0``,
    :func:`_homogeneous`), solved in float64 and stored in float32 (the pair points only enter
    through the σ = 150 mm weights): ``Q [3, K, B]`` (0 where invalid) and ``qm [K, B]`` (1 where
    both detections are usable and the system is regular)."""
    c0, c1, c2 = center[0], center[1], center[2]
    homog = hiters > 0
    for i in range(pa.shape[0]):
        a, b = pa[i], pb[i]
        if homog:
            n_slow = _pairs_loop(G, m, a, b, i, nb_, Q, qm, c0, c1, c2, scale, True)
        else:
            n_slow = _pairs_loop(G, m, a, b, i, nb_, Q, qm, c0, c1, c2, scale, False)
        if n_slow > 0:  # the exact 4×4 eigenvector where Newton did not settle (rare, see _homogeneous)
            for j in range(nb_):
                if qm[i, j] > 1:
                    X0, X1, X2 = _homogeneous_slow(
                        G[a, 0, j] + G[b, 0, j], G[a, 1, j] + G[b, 1, j], G[a, 2, j] + G[b, 2, j],
                        G[a, 3, j] + G[b, 3, j], G[a, 4, j] + G[b, 4, j], G[a, 5, j] + G[b, 5, j],
                        G[a, 6, j] + G[b, 6, j], G[a, 7, j] + G[b, 7, j], G[a, 8, j] + G[b, 8, j],
                        G[a, 9, j] + G[b, 9, j], c0, c1, c2, scale, M4[0], M4[1], PAIR_STEP_TOL,
                        np.float64(Q[0, i, j]), np.float64(Q[1, i, j]), np.float64(Q[2, i, j]))
                    ok = math.isfinite(X0) and math.isfinite(X1) and math.isfinite(X2)
                    Q[0, i, j] = np.float32(X0) if ok else np.float32(0.0)
                    Q[1, i, j] = np.float32(X1) if ok else np.float32(0.0)
                    Q[2, i, j] = np.float32(X2) if ok else np.float32(0.0)
                    qm[i, j] = np.float32(1.0) if ok else np.float32(0.0)


@nb.njit(**_OPT)
def _row_sums(A, nb_, out):
    """``out[:nb_] = Σ_i A[i, :nb_]`` (one written array per loop, so it vectorises)."""
    for j in range(nb_):
        out[j] = 0.0
    for i in range(A.shape[0]):
        for j in range(nb_):
            out[j] += A[i, j]


@nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"afn", "arcp", "contract"}, inline="always")
def _inv_dist(Q, qm, i, l, z0, z1, z2, eps2):
    """``(q, d0, d1, d2)``: pair ``i``'s offset from ``z`` at lane ``l`` and its weight ``qm / |d|``."""
    d0, d1, d2 = Q[0, i, l] - z0, Q[1, i, l] - z1, Q[2, i, l] - z2
    return qm[i, l] / math.sqrt(max(d0 * d0 + d1 * d1 + d2 * d2, eps2)), d0, d1, d2


@nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"afn", "arcp", "contract"})
def _weiszfeld_sweep(Q, qm, z, s, K, L, eps2):
    """One Weiszfeld sweep over the first ``L`` columns: ``s[0] = Σ 1/d``, ``s[1, 2, 4] = Σ (q − z)/d``
    (``d`` floored at √eps2). Four pairs per pass over the lanes, so the sums and ``z`` stay in
    registers for four pairs (the loop is bound by memory traffic, not arithmetic). The only
    approximate-math code of the kernels (``1/√`` is the hardware estimate refined by one Newton
    step, ~1e-7 relative, float32 anyway)."""
    for l in range(L):
        s[0, l] = s[1, l] = s[2, l] = s[4, l] = np.float32(0.0)
    K4 = K - K % 4
    for i in range(0, K4, 4):
        for l in range(L):  # vectorised over the active points
            z0, z1, z2 = z[0, l], z[1, l], z[2, l]
            qa, a0, a1, a2 = _inv_dist(Q, qm, i, l, z0, z1, z2, eps2)
            qb, b0, b1, b2 = _inv_dist(Q, qm, i + 1, l, z0, z1, z2, eps2)
            qc, c0, c1, c2 = _inv_dist(Q, qm, i + 2, l, z0, z1, z2, eps2)
            qd, e0, e1, e2 = _inv_dist(Q, qm, i + 3, l, z0, z1, z2, eps2)
            s[0, l] += (qa + qb) + (qc + qd)
            s[1, l] += (a0 * qa + b0 * qb) + (c0 * qc + e0 * qd)
            s[2, l] += (a1 * qa + b1 * qb) + (c1 * qc + e1 * qd)
            s[4, l] += (a2 * qa + b2 * qb) + (c2 * qc + e2 * qd)
    for i in range(K4, K):
        for l in range(L):
            q, d0, d1, d2 = _inv_dist(Q, qm, i, l, z[0, l], z[1, l], z[2, l], eps2)
            s[0, l] += q
            s[1, l] += d0 * q
            s[2, l] += d1 * q
            s[4, l] += d2 * q


@nb.njit(**_OPT)
def _weiszfeld_block(Q, qm, nb_, tol, y, Qc, qmc, z, s, act, idx):
    """Weiszfeld geometric median of each point's valid pair points (``Q, qm`` from
    :func:`_pairs_block`), started at their centroid; a point stops after ``WEISZFELD_MAX_ITER``
    or once its (over-relaxed, × ``WEISZFELD_RELAX``) step is < ``tol`` (it is then frozen, exactly
    as in a per-point loop). Result
    ``y [3, B]`` float64 (NaN where no pair is valid; a single valid pair is its own median).

    The iteration runs in float32 (≈ 1e-4 mm resolution in the scaled frame, far below the 1e-2 mm
    tolerance; the median only enters through weights with σ = 150 mm), which doubles the SIMD
    width. Sweeps run over ``Q`` in place while more than 1/``COMPACT`` of the block is still live
    (converged points are frozen by a 0/1 live flag); then the live points are gathered into the
    front of one of the two buffers ``Qc [2, 3, K, B], qmc [2, K, B]`` (``act`` maps them back) and
    the sweeps go on there, re-compacting into the other buffer each time the live share falls to
    1/``COMPACT`` again. ``Q, qm`` are left unchanged. Scratch ``z [3, B]``, ``s [5, B]`` float32
    (``s[3]``: live flags), ``idx [B]`` int64.
    """
    K = qm.shape[0]
    zero, one = np.float32(0.0), np.float32(1.0)
    for c in range(3):  # centroid start
        _row_sums(Q[c], nb_, z[c])
    _row_sums(qm, nb_, s[0])
    for j in range(nb_):
        n = s[0, j]
        y[0, j] = z[0, j] / n if n > 0 else np.nan
        y[1, j] = z[1, j] / n if n > 0 else np.nan
        y[2, j] = z[2, j] / n if n > 0 else np.nan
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
        if n_live * COMPACT <= L:  # compact: write the converged back, gather the live to the front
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
            for l in range(k, L):
                act[l] = -1
            buf = 1 - buf  # gather into the other buffer (no overlap, so the loops vectorise)
            Qn, qmn = Qc[buf], qmc[buf]
            for i in range(K):
                for kk in range(k):
                    src = idx[kk]
                    Qn[0, i, kk] = Qs[0, i, src]
                    Qn[1, i, kk] = Qs[1, i, src]
                    Qn[2, i, kk] = Qs[2, i, src]
                    qmn[i, kk] = qms[i, src]
            L = k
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


@nb.njit(**_OPT)
def _median_weights_block(Q, qm, y, m, pidx, nb_, s, E, V, w, cnts, alo, ahi, xlo, xhi, bits):
    """Per-camera weights of the published method: the median over the camera's valid pairs of
    ``exp(−e²)``, ``e`` = pair point's distance from ``y`` × ``s`` (scale/σ); 0 where unusable or
    no pair is valid. ``exp`` is monotone, so the squared distances (float32, ``E [K, B]``, +inf
    for invalid pairs) are sorted (branch-free odd-even transposition network over
    ``V [C−1, B]``) and only the middle one(s) exp'd in float64. Scratch: ``cnts`` ``[B]`` int64,
    ``alo, ahi, xlo, xhi`` ``[B]`` float64, ``bits`` ``[B]`` int64."""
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
        _exp_nonpos(alo, xlo, bits, nb_)
        if n_even > 0:  # an even count averages the two middle weights
            _exp_nonpos(ahi, xhi, bits, nb_)
        else:
            for j in range(nb_):
                xhi[j] = xlo[j]
        for j in range(nb_):
            cnt = cnts[j]
            v = xlo[j] if cnt % 2 == 1 else 0.5 * (xlo[j] + xhi[j])
            w[c, j] = v if (cnt > 0) & (m[c, j] > 0) else 0.0


@nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _reprojection_args(Xf, puf, pvf, R, t, intr, dist, isp, bu, bv, nb_, arg):
    """float32 ``arg[:nb_] = −e²·isp``, ``e`` the pixel distance of the projection of ``Xf [3, B]``
    (scaled frame) through one camera (full distortion model) from its detection ``puf, pvf`` less
    the camera's bias ``(bu, bv)`` (detection − projection; 0 for a plain reprojection error)."""
    r00, r01, r02 = np.float32(R[0, 0]), np.float32(R[0, 1]), np.float32(R[0, 2])
    r10, r11, r12 = np.float32(R[1, 0]), np.float32(R[1, 1]), np.float32(R[1, 2])
    r20, r21, r22 = np.float32(R[2, 0]), np.float32(R[2, 1]), np.float32(R[2, 2])
    t0, t1, t2 = np.float32(t[0]), np.float32(t[1]), np.float32(t[2])
    fx, fy, cx, cy, sk = np.float32(intr[0]), np.float32(intr[1]), np.float32(intr[2]), np.float32(intr[3]), np.float32(intr[4])
    k1, k2, p1, p2 = np.float32(dist[0]), np.float32(dist[1]), np.float32(dist[2]), np.float32(dist[3])
    k3, k4, k5, k6 = np.float32(dist[4]), np.float32(dist[5]), np.float32(dist[6]), np.float32(dist[7])
    one = np.float32(1.0)
    for j in range(nb_):  # vectorised projection
        X0, X1, X2 = Xf[0, j], Xf[1, j], Xf[2, j]
        iz = one / (r20 * X0 + r21 * X1 + r22 * X2 + t2)
        x = (r00 * X0 + r01 * X1 + r02 * X2 + t0) * iz
        y = (r10 * X0 + r11 * X1 + r12 * X2 + t1) * iz
        xd, yd = _distort(x, y, k1, k2, p1, p2, k3, k4, k5, k6, True, one)
        u, v = _to_pixels(xd, yd, fx, fy, cx, cy, sk)
        du = u - puf[j] + bu
        dv = v - pvf[j] + bv
        arg[j] = -(du * du + dv * dv) * isp


@nb.njit(**_OPT)
def _refine_block(G, m, pu, pv, R, ts, intr, dist, inv_sp2, iters, nb_, X, w, Y, wn, S, wmax, F, bits32,
                  center, scale, hiters, M4, w0):
    """Pixel-space refinement: ``iters`` rounds of re-weighting every usable detection by
    ``exp(−e_px²/σ_c²)`` of its reprojection error less the camera's bias (full distortion model;
    ``inv_sp2 [C, 3]`` = 1/σ_c², bias x, bias y px per camera), times the base weights ``w0 [C, B]``
    (the published ones for the adaptive refinement, 1 for a fixed σ_px), and re-solving (float64, as :func:`_solve_block`);
    a point keeps its previous ``X``/``w`` when fewer than two cameras keep a weight ≥ 1e-3 or the
    new solve is singular (so it never turns a solved point into NaN).

    The weights alone are computed in float32 (twice the SIMD width): the projection of the
    scaled-frame point and the residual are good to ~2e-4 px, which moves a weight by < 1e-4
    relative at e = 10 px. Scratch ``F [2C + 3 + C + C, B]`` float32 (pixels, point, arguments,
    weights), ``bits32 [B]`` int32."""
    C = m.shape[0]
    puf, pvf, Xf, arg, wf = F[:C], F[C:2 * C], F[2 * C:2 * C + 3], F[2 * C + 3:3 * C + 3], F[3 * C + 3:4 * C + 3]
    for c in range(C):
        for j in range(nb_):
            puf[c, j] = np.float32(pu[c, j])
            pvf[c, j] = np.float32(pv[c, j])
    for _ in range(iters):
        for j in range(nb_):
            Xf[0, j], Xf[1, j], Xf[2, j] = np.float32(X[0, j]), np.float32(X[1, j]), np.float32(X[2, j])
        for c in range(C):
            _reprojection_args(Xf, puf[c], pvf[c], R[c], ts[c], intr[c], dist[c], np.float32(inv_sp2[c, 0]),
                               np.float32(inv_sp2[c, 1]), np.float32(inv_sp2[c, 2]), nb_, arg[c])
            _exp_nonpos32(arg[c], wf[c], bits32, nb_)
            for j in range(nb_):
                q = np.float64(wf[c, j])
                wn[c, j] = q * w0[c, j] if (m[c, j] > 0) & (q == q) else 0.0
        _solve_block(G, wn, m, nb_, Y, S, wmax, center, scale, hiters, M4)
        for j in range(nb_):
            wmax[j] = 0.0  # now: the number of detections keeping a weight ≥ MIN_REFINE_WEIGHT
        for c in range(C):
            for j in range(nb_):
                wmax[j] += 1.0 if wn[c, j] >= MIN_REFINE_WEIGHT else 0.0
        for j in range(nb_):
            keep = (wmax[j] >= 2) & (abs(Y[0, j]) < np.inf) & (abs(Y[1, j]) < np.inf) & (abs(Y[2, j]) < np.inf)
            wmax[j] = 1.0 if keep else 0.0
            X[0, j] = Y[0, j] if keep else X[0, j]
            X[1, j] = Y[1, j] if keep else X[1, j]
            X[2, j] = Y[2, j] if keep else X[2, j]
        for c in range(C):
            for j in range(nb_):
                w[c, j] = wn[c, j] if wmax[j] > 0 else w[c, j]


@nb.njit(**_OPT)
def _gate_block(kp, n0, nb_, gate, intr, dist, pu, pv, pc, xs, ys, res, m):
    """Points ``n0 … n0+nb_−1``: pixels into ``pu, pv [C, B]`` (contiguous, so the loops vectorise),
    undistorted ``xs, ys [C, B]`` and the usable flags ``m [C, B]`` (finite coordinates and
    confidence, confidence ≥ ``gate``, finite undistortion). Where the fixed steps of
    :func:`_undistort_block` did not converge (rare) the point is undistorted again by
    :func:`undistort1`. Scratch ``pc [B]`` (confidences), ``res [C, B]``."""
    C = kp.shape[0]
    tol2 = BLOCK_NEWTON_TOL * BLOCK_NEWTON_TOL
    inf = np.inf
    for c in range(C):
        for j in range(nb_):
            pu[c, j] = kp[c, n0 + j, 0]
            pv[c, j] = kp[c, n0 + j, 1]
            pc[j] = kp[c, n0 + j, 2]
        _undistort_block(pu[c, :nb_], pv[c, :nb_], xs[c], ys[c], res[c],
                         intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4], dist[c, 0], dist[c, 1],
                         dist[c, 2], dist[c, 3], dist[c, 4], dist[c, 5], dist[c, 6], dist[c, 7])
        n_slow = 0
        for j in range(nb_):  # vectorised; NaN fails every comparison
            ok = (abs(pu[c, j]) < inf) & (abs(pv[c, j]) < inf) & (abs(pc[j]) < inf) & (pc[j] >= gate)
            conv = res[c, j] < tol2
            fin = (abs(xs[c, j]) < inf) & (abs(ys[c, j]) < inf)
            m[c, j] = 1.0 if ok & conv & fin else 0.0
            n_slow += ok & ~conv
        if n_slow > 0:
            for j in range(nb_):
                ok = (abs(pu[c, j]) < inf) & (abs(pv[c, j]) < inf) & (abs(pc[j]) < inf) & (pc[j] >= gate)
                if ok and not res[c, j] < tol2:
                    xd, yd = _from_pixels(pu[c, j], pv[c, j], intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3],
                                          intr[c, 4])
                    xs[c, j], ys[c, j] = undistort1(xd, yd, dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3],
                                                    dist[c, 4], dist[c, 5], dist[c, 6], dist[c, 7])
                    m[c, j] = 1.0 if math.isfinite(xs[c, j]) and math.isfinite(ys[c, j]) else 0.0


@nb.njit(**_OPT)
def _store_block(xs, ys, m, n0, nb_, und):
    """The block's undistorted detections into ``und [2, C, N]`` (NaN where unusable)."""
    for c in range(m.shape[0]):
        for j in range(nb_):
            ok = m[c, j] > 0
            und[0, c, n0 + j] = xs[c, j] if ok else np.nan
            und[1, c, n0 + j] = ys[c, j] if ok else np.nan


@nb.njit(**_OPT)
def _stored_block(kp, und, n0, nb_, pu, pv, xs, ys, m):
    """What :func:`_gate_block` gives, from the detections undistorted by an earlier pass
    (:func:`_store_block`; the usable flags are where they are finite)."""
    inf = np.inf
    for c in range(m.shape[0]):
        for j in range(nb_):
            pu[c, j] = kp[c, n0 + j, 0]
            pv[c, j] = kp[c, n0 + j, 1]
            x, y = und[0, c, n0 + j], und[1, c, n0 + j]
            ok = (abs(x) < inf) & (abs(y) < inf)
            xs[c, j] = x if ok else 0.0
            ys[c, j] = y if ok else 0.0
            m[c, j] = 1.0 if ok else 0.0


@nb.njit(**_OPT)
def _residual_block(X, pu, pv, m, R, ts, intr, dist, n0, nb_, res_out):
    """Signed reprojection residuals (detection − projection, px, float64 projection through the
    full distortion model) of the block's scaled-frame points ``X [3, B]`` into
    ``res_out [2, C, N]`` (float32; NaN where the detection is unusable or the point NaN) — what the
    adaptive refinement's per-camera scale is estimated from."""
    C = m.shape[0]
    for c in range(C):
        r00, r01, r02, r10, r11, r12 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2], R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22, t0, t1, t2 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2], ts[c, 0], ts[c, 1], ts[c, 2]
        fx, fy, cx, cy, sk = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4]
        k1, k2, p1, p2, k3, k4, k5, k6 = (dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4], dist[c, 5],
                                          dist[c, 6], dist[c, 7])
        for j in range(nb_):  # vectorised projection
            X0, X1, X2 = X[0, j], X[1, j], X[2, j]
            iz = 1.0 / (r20 * X0 + r21 * X1 + r22 * X2 + t2)
            x = (r00 * X0 + r01 * X1 + r02 * X2 + t0) * iz
            y = (r10 * X0 + r11 * X1 + r12 * X2 + t1) * iz
            u, v = _to_pixels(*_distort(x, y, k1, k2, p1, p2, k3, k4, k5, k6), fx, fy, cx, cy, sk)
            ok = m[c, j] > 0
            res_out[0, c, n0 + j] = np.float32(pu[c, j] - u) if ok else np.float32(np.nan)
            res_out[1, c, n0 + j] = np.float32(pv[c, j] - v) if ok else np.float32(np.nan)


@nb.njit(**_OPT)
def _output_block(X, w, m, n0, nb_, center, scale, X_out, w_out, ncam_out, conf_out, T):
    """Write the block's points (world mm; NaN with fewer than 2 usable detections or a singular
    system), final weights, usable counts and 3D confidences Σw²/Σw into the output arrays
    (loops over the points, so they vectorise). Scratch ``T [4, B]``."""
    C = m.shape[0]
    for j in range(nb_):
        T[0, j] = T[2, j] = T[3, j] = 0.0
    for c in range(C):
        for j in range(nb_):
            T[0, j] += 1.0 if m[c, j] > 0 else 0.0
    for j in range(nb_):
        good = (T[0, j] >= 2) & (abs(X[0, j]) < np.inf) & (abs(X[1, j]) < np.inf) & (abs(X[2, j]) < np.inf)
        T[1, j] = 1.0 if good else 0.0
        ncam_out[n0 + j] = np.int64(T[0, j])
        X_out[n0 + j, 0] = X[0, j] * scale + center[0] if good else np.nan
        X_out[n0 + j, 1] = X[1, j] * scale + center[1] if good else np.nan
        X_out[n0 + j, 2] = X[2, j] * scale + center[2] if good else np.nan
    for c in range(C):
        for j in range(nb_):
            q = w[c, j] if (T[1, j] > 0) & (m[c, j] > 0) else 0.0
            w_out[c, n0 + j] = q
            T[2, j] += q
            T[3, j] += q * q
    for j in range(nb_):
        conf_out[n0 + j] = T[3, j] / T[2, j] if T[1, j] > 0 else np.nan


# ---- driver ----------------------------------------------------------------------------------

@nb.njit(parallel=True, **_OPT)
def triangulate_points(kp, wts, X_init, gate, mode, K, dist, R, ts, center, scale, sigma_mm, inv_sp2, refine_iters,
                       hiters, X_out, w_out, ncam_out, conf_out, res_out, und):
    """Triangulate every point; results go to the output arrays.

    Args:
        kp: ``[C, N, 3]`` x px, y px, confidence; a detection is usable where its coordinates and
            confidence are finite, the confidence is ≥ ``gate`` and the undistortion is finite.
        wts: ``[C, N]`` weights of the weighted DLT (``mode`` 0; ``[C, 0]``: the confidences), the
            starting weights of ``mode`` 2 (refine); unused by ``mode`` 1 (robust).
        X_init: ``[N, 3]`` world mm, the starting points of ``mode`` 2 (``[0, 3]`` otherwise).
        K: ``[C, 3, 3]``; dist: ``[C, 8]``; R: ``[C, 3, 3]``; ts: ``[C, 3]`` scaled-frame
            translations; center ``[3]`` mm, scale mm: the scaled frame.
        sigma_mm, inv_sp2 ``[C, 3]`` (1/σ_px², bias x, bias y px per camera), refine_iters: robust parameters
            (``refine_iters`` 0: no refinement; ``mode`` 1 refines after the published method,
            ``mode`` 2 refines ``X_init``).
        hiters: > 0: the homogeneous DLT (:func:`_homogeneous`); 0: inhomogeneous.
        X_out: ``[N, 3]`` world mm, NaN where fewer than 2 detections are usable or the system is
            singular; w_out: ``[C, N]`` final weights (0 where unusable or the point is NaN);
            ncam_out: ``[N]`` int64 usable detections; conf_out: ``[N]`` Σw²/Σw (NaN where the
            point is NaN); res_out: ``[2, C, N]`` float32 signed residuals of the points
            (:func:`_residual_block`; ``[2, C, 0]``: not computed).
        und: ``[2, C, N]`` the undistorted normalised detections (NaN where unusable): written by
            ``mode`` 1 and read by ``mode`` 2 instead of gating and undistorting ``kp`` again (the
            adaptive refinement's second pass); ``[2, C, 0]``: neither.
    """
    C, N = kp.shape[0], kp.shape[1]
    B = BLOCK
    intr = np.empty((C, 5))
    for c in range(C):
        intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4] = K[c, 0, 0], K[c, 1, 1], K[c, 0, 2], K[c, 1, 2], K[c, 0, 1]
    nK = C * (C - 1) // 2
    pa = np.empty(nK, dtype=np.int64)
    pb = np.empty_like(pa)
    pidx = np.zeros((C, C), dtype=np.int64)
    i = 0
    for a in range(C):
        for b in range(a + 1, C):
            pa[i], pb[i] = a, b
            pidx[a, b] = pidx[b, a] = i
            i += 1
    robust = mode == MODE_ROBUST
    refine_only = mode == MODE_REFINE
    n_blocks = (N + B - 1) // B
    n_tasks = (n_blocks + TASK_BLOCKS - 1) // TASK_BLOCKS
    for task in nb.prange(n_tasks):
        # scratch allocated once per task of TASK_BLOCKS blocks, not per block (the ~25
        # allocations cost ~2 µs, a few % of a block's work)
        pu, pv, pc = np.empty((C, B)), np.empty((C, B)), np.empty(B)
        xs, ys, res, m = np.empty((C, B)), np.empty((C, B)), np.empty((C, B)), np.empty((C, B))
        G, w, X = np.empty((C, 10, B)), np.empty((C, B)), np.empty((3, B))
        wmax, bits, S = np.empty(B), np.empty(B, dtype=np.int64), np.empty((10, B))
        Q, Qc = np.empty((3, nK, B), dtype=np.float32), np.empty((2, 3, nK, B), dtype=np.float32)
        qm, qmc = np.empty((nK, B), dtype=np.float32), np.empty((2, nK, B), dtype=np.float32)
        idx = np.empty(B, dtype=np.int64)
        y, z, s5 = np.empty((3, B)), np.empty((3, B), dtype=np.float32), np.empty((5, B), dtype=np.float32)
        act, s4 = np.empty(B, dtype=np.int64), np.empty((4, B))
        E, V = np.empty((nK, B), dtype=np.float32), np.empty((max(C - 1, 1), B), dtype=np.float32)
        Y, wn = np.empty((3, B)), np.empty((C, B))
        F, bits32 = np.empty((4 * C + 3, B), dtype=np.float32), np.empty(B, dtype=np.int32)
        M4, w0 = np.empty((2, 4, 4)), np.empty((C, B))
        for blk in range(task * TASK_BLOCKS, min(n_blocks, (task + 1) * TASK_BLOCKS)):
            n0 = blk * B
            nb_ = min(N, n0 + B) - n0
            if refine_only and und.shape[2] > 0:
                _stored_block(kp, und, n0, nb_, pu, pv, xs, ys, m)
            else:
                _gate_block(kp, n0, nb_, gate, intr, dist, pu, pv, pc, xs, ys, res, m)
                if und.shape[2] > 0:
                    _store_block(xs, ys, m, n0, nb_, und)
            _normal_block(xs, ys, m, R, ts, nb_, G)
            if refine_only:
                for j in range(nb_):
                    X[0, j] = (X_init[n0 + j, 0] - center[0]) / scale
                    X[1, j] = (X_init[n0 + j, 1] - center[1]) / scale
                    X[2, j] = (X_init[n0 + j, 2] - center[2]) / scale
                for c in range(C):
                    for j in range(nb_):
                        w[c, j] = wts[c, n0 + j] if m[c, j] > 0 else 0.0
                        w0[c, j] = w[c, j]  # the refined weights are these × the pixel weights
                _refine_block(G, m, pu, pv, R, ts, intr, dist, inv_sp2, refine_iters, nb_,
                              X, w, Y, wn, S, wmax, F, bits32, center, scale, hiters, M4, w0)
                _output_block(X, w, m, n0, nb_, center, scale, X_out, w_out, ncam_out, conf_out, s4)
                continue
            if robust and nK > 0:
                _pairs_block(G, m, pa, pb, nb_, Q, qm, center, scale, hiters, M4)
                _weiszfeld_block(Q, qm, nb_, WEISZFELD_TOL_MM / scale, y, Qc, qmc, z, s5, act, idx)
                _median_weights_block(Q, qm, y, m, pidx, nb_, scale / sigma_mm, E, V, w, act, s4[0], s4[1],
                                      s4[2], s4[3], bits)
            elif robust:
                w[:] = 0.0
            elif wts.shape[1] == 0:  # weighted DLT with the confidences as weights
                for c in range(C):
                    for j in range(nb_):
                        w[c, j] = kp[c, n0 + j, 2] if m[c, j] > 0 else 0.0
            else:
                for c in range(C):
                    for j in range(nb_):
                        w[c, j] = wts[c, n0 + j] if m[c, j] > 0 else 0.0
            _solve_block(G, w, m, nb_, X, S, wmax, center, scale, hiters, M4)
            if robust and refine_iters > 0:
                for c in range(C):
                    for j in range(nb_):
                        w0[c, j] = 1.0  # fixed σ_px: the pixel weights replace the published ones
                _refine_block(G, m, pu, pv, R, ts, intr, dist, inv_sp2, refine_iters, nb_,
                              X, w, Y, wn, S, wmax, F, bits32, center, scale, hiters, M4, w0)
            if res_out.shape[2] > 0:
                _residual_block(X, pu, pv, m, R, ts, intr, dist, n0, nb_, res_out)
            _output_block(X, w, m, n0, nb_, center, scale, X_out, w_out, ncam_out, conf_out, s4)
