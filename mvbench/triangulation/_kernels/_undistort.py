"""Stage 1: gate the detections and undistort them (the lens model of :mod:`mvbench.lens`,
compiled from its source), vectorised over a block's points with a scalar fallback."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mvbench import lens
from mvbench._numba import INLINE, OPT

NEWTON_MAX_ITER = 20
NEWTON_TOL = 1e-10  # |step| below this: the next error would be ~1e-20 (quadratic convergence)
BLOCK_NEWTON_TOL = 1e-8  # a last step below this leaves an error ~K·1e-16 (K ≈ |D''/2D'| < 1)
FIXED_POINT_MAX_ITER = 200  # fallback where Newton does not converge
FIXED_POINT_TOL = 1e-14

fp_step = nb.njit(**OPT)(lens.undistort_fixed_point_step)
newton_step = nb.njit(**OPT)(lens.undistort_newton_step)
distort = nb.njit(**OPT)(lens.distort_xy)
from_pixels = nb.njit(**OPT)(lens.from_pixels)
to_pixels = nb.njit(**OPT)(lens.to_pixels)


@nb.njit(**OPT)
def undistort1(x0, y0, d):
    """Invert the OpenCV distortion ``d [8]`` at one distorted normalised point ``(x0, y0)``.

    Two fixed-point steps (OpenCV's iteration) then Newton with the analytic 2×2 Jacobian until a
    step is < 1e-10; if Newton does not converge (or leaves the finite range) the plain fixed-point
    iteration is run instead, to 1e-14 or 200 steps. Returns ``(x, y)`` (NaN in → NaN out).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]
    x, y = fp_step(x0, y0, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
    x, y = fp_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
    for _ in range(NEWTON_MAX_ITER):
        x, y, s2 = newton_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
        if s2 < NEWTON_TOL * NEWTON_TOL:
            return x, y
        if not (math.isfinite(x) and math.isfinite(y)):
            break
    if not (math.isfinite(x0) and math.isfinite(y0)):
        return x0, y0
    x, y = x0, y0  # fallback: the fixed-point iteration run to convergence
    for _ in range(FIXED_POINT_MAX_ITER):
        xn, yn = fp_step(x, y, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6)
        step = max(abs(xn - x), abs(yn - y))
        x, y = xn, yn
        if step < FIXED_POINT_TOL:
            break
    return x, y


@nb.njit(**INLINE)
def _normalised(U, V, j, cx, cy, sk, ifx, ify):
    """Pixel ``j`` of ``U, V`` in distorted normalised coordinates (``ifx, ify = 1/fx, 1/fy``: two
    multiplications instead of :func:`mvbench.lens.from_pixels`' two divisions, ≤ 1 ulp apart)."""
    y0 = (V[j] - cy) * ify
    return (U[j] - cx - sk * y0) * ifx, y0


@nb.njit(**INLINE)
def _undistort_loop(U, V, xs, ys, res, intr, d, rational):
    """The loops of :func:`_undistort_block`, inlined there with a constant ``rational``: one loop
    per step, the iterate kept in ``xs, ys`` and ``(x0, y0)`` recomputed from the pixels in each.

    One loop doing all four steps is slower (docs/internals.md, "Why the kernels are written as
    they are"): its iteration is a chain of four dependent steps, each ending in a division, longer
    than the out-of-order window, so consecutive iterations barely overlap; a one-step iteration is
    short enough that several do."""
    fx, fy, cx, cy, sk = intr[0], intr[1], intr[2], intr[3], intr[4]
    ifx, ify = 1.0 / fx, 1.0 / fy
    k1, k2, p1, p2, k3, k4, k5, k6 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]
    for j in range(U.size):
        x0, y0 = _normalised(U, V, j, cx, cy, sk, ifx, ify)
        xs[j], ys[j] = fp_step(x0, y0, x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
    for j in range(U.size):
        x0, y0 = _normalised(U, V, j, cx, cy, sk, ifx, ify)
        xs[j], ys[j] = fp_step(xs[j], ys[j], x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
    for j in range(U.size):
        x0, y0 = _normalised(U, V, j, cx, cy, sk, ifx, ify)
        xs[j], ys[j], _ = newton_step(xs[j], ys[j], x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)
    for j in range(U.size):
        x0, y0 = _normalised(U, V, j, cx, cy, sk, ifx, ify)
        xs[j], ys[j], res[j] = newton_step(xs[j], ys[j], x0, y0, k1, k2, p1, p2, k3, k4, k5, k6, rational)


@nb.njit(**OPT)
def _undistort_block(U, V, xs, ys, res, intr, d):
    """Undistort pixels ``U, V`` ``[n]`` of one camera (``intr [5]``, ``d [8]``) with a fixed 2
    fixed-point + 2 Newton steps (branch-free loops the compiler vectorises) into ``xs, ys``;
    ``res`` gets the last step², which the caller checks against ``BLOCK_NEWTON_TOL²`` (falling
    back to :func:`undistort1` where it fails: ~1 % of detections at k1 ≈ −0.3). The usual 5-term
    model (k4 = k5 = k6 = 0) runs loops compiled without the rational terms."""
    if d[5] == 0.0 and d[6] == 0.0 and d[7] == 0.0:
        _undistort_loop(U, V, xs, ys, res, intr, d, False)
    else:
        _undistort_loop(U, V, xs, ys, res, intr, d, True)


@nb.njit(**OPT)
def gate_block(kp, n0, nb_, gate, rig, pu, pv, pc, xs, ys, res, m):
    """Points ``n0 … n0+nb_−1``: pixels into ``pu, pv [C, B]`` (contiguous, so the loops vectorise),
    undistorted ``xs, ys [C, B]`` and the usable flags ``m [C, B]`` (finite coordinates and
    confidence, confidence ≥ ``gate``, finite undistortion). Where the fixed steps of
    :func:`_undistort_block` did not converge (rare) the point is undistorted again by
    :func:`undistort1`. ``rig``: :class:`KernelRig`. Scratch ``pc [B]`` (confidences), ``res [C, B]``."""
    C = kp.shape[0]
    intr, dist = rig.intr, rig.dist
    tol2 = BLOCK_NEWTON_TOL * BLOCK_NEWTON_TOL
    inf = np.inf
    for c in range(C):
        for j in range(nb_):
            pu[c, j] = kp[c, n0 + j, 0]
            pv[c, j] = kp[c, n0 + j, 1]
            pc[j] = kp[c, n0 + j, 2]
        _undistort_block(pu[c, :nb_], pv[c, :nb_], xs[c], ys[c], res[c], intr[c], dist[c])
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
                    xd, yd = from_pixels(
                        pu[c, j], pv[c, j], intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4]
                    )
                    xs[c, j], ys[c, j] = undistort1(xd, yd, dist[c])
                    m[c, j] = 1.0 if math.isfinite(xs[c, j]) and math.isfinite(ys[c, j]) else 0.0


@nb.njit(**OPT)
def store_block(xs, ys, m, n0, nb_, und):
    """The block's undistorted detections into ``und [2, C, N]`` (NaN where unusable)."""
    for c in range(m.shape[0]):
        for j in range(nb_):
            ok = m[c, j] > 0
            und[0, c, n0 + j] = xs[c, j] if ok else np.nan
            und[1, c, n0 + j] = ys[c, j] if ok else np.nan


@nb.njit(**OPT)
def stored_block(kp, und, n0, nb_, pu, pv, xs, ys, m):
    """What :func:`gate_block` gives, from the detections undistorted by an earlier pass
    (:func:`store_block`; the usable flags are where they are finite)."""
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
