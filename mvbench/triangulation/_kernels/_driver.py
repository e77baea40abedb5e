"""The parallel driver: one ``prange`` loop over tasks of blocks, each block through the stages."""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench._numba import OPT
from mvbench.triangulation._kernels._common import BLOCK, MODE_REFINE, MODE_ROBUST, TASK_BLOCKS
from mvbench.triangulation._kernels._output import output_block
from mvbench.triangulation._kernels._pairs import pairs_block
from mvbench.triangulation._kernels._refine import refine_block, residual_block
from mvbench.triangulation._kernels._solve import normal_block, solve_block
from mvbench.triangulation._kernels._undistort import gate_block, store_block, stored_block
from mvbench.triangulation._kernels._weights import median_weights_block
from mvbench.triangulation._kernels._weiszfeld import WEISZFELD_TOL_MM, weiszfeld_block


@nb.njit(**OPT)
def _pairs_of(C):
    """``(pa, pb, pidx)``: the camera pairs ``(pa[i], pb[i])``, ``a < b``, and ``pidx[a, b]`` = ``i``."""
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
    return pa, pb, pidx


@nb.njit(parallel=True, **OPT)
def triangulate_points(kp, wts, X_init, rig, opts, out):
    """Triangulate every point; results go to ``out``.

    Args:
        kp: ``[C, N, 3]`` x px, y px, confidence; a detection is usable where its coordinates and
            confidence are finite, the confidence is ≥ ``opts.gate`` and the undistortion is finite.
        wts: ``[C, N]`` weights of the weighted DLT (``MODE_WEIGHTED``; ``[C, 0]``: the
            confidences), the starting weights of ``MODE_REFINE``; unused by ``MODE_ROBUST``.
        X_init: ``[N, 3]`` world mm, the starting points of ``MODE_REFINE`` (``[0, 3]`` otherwise).
        rig: :class:`KernelRig`.
        opts: :class:`Options` (``refine_iters`` 0: no refinement; ``MODE_ROBUST`` refines after the
            published method with ``refine_iters > 0``, ``MODE_REFINE`` refines ``X_init``).
        out: :class:`Outputs`: points NaN where fewer than 2 detections are usable, the system is
            singular or the point is behind a camera that weighs in (:func:`output_block`); weights
            0 where unusable or the point is NaN; confidence Σw²/Σw (NaN where the point is NaN);
            residuals: signed, float32 (``[2, C, 0]``: not computed), written by
            ``MODE_ROBUST`` and read by ``MODE_REFINE`` (its first round's errors); undistorted:
            the normalised detections (NaN where unusable), written by ``MODE_ROBUST`` and read by
            ``MODE_REFINE`` instead of gating and undistorting ``kp`` again (the adaptive
            refinement's second pass); ``[2, C, 0]``: neither.
    """
    C, N = kp.shape[0], kp.shape[1]
    B = BLOCK
    pa, pb, pidx = _pairs_of(C)
    nK = pa.shape[0]
    homog = opts.homogeneous
    robust = opts.mode == MODE_ROBUST
    refine_only = opts.mode == MODE_REFINE
    und, res_out = out.undistorted, out.residuals
    n_blocks = (N + B - 1) // B
    n_tasks = (n_blocks + TASK_BLOCKS - 1) // TASK_BLOCKS
    for task in nb.prange(n_tasks):
        # scratch allocated once per task of TASK_BLOCKS blocks, not per block (the ~25
        # allocations cost ~2 µs, a few % of a block's work)
        pu, pv, pc = np.empty((C, B)), np.empty((C, B)), np.empty(B)
        xs, ys, res, m = np.empty((C, B)), np.empty((C, B)), np.empty((C, B)), np.empty((C, B))
        G, w, X = np.empty((C, 10 * B)), np.empty((C, B)), np.empty((3, B))
        wmax, S = np.empty(B), np.empty(10 * B)
        Q, qm = np.empty((3, nK, B), dtype=np.float32), np.empty((nK, B), dtype=np.float32)
        y, act, s4 = np.empty((3, B)), np.empty(B, dtype=np.int64), np.empty((4, B))
        weiszfeld_scratch = (
            np.empty((2, 3, nK, B), dtype=np.float32),
            np.empty((2, nK, B), dtype=np.float32),
            np.empty((3, B), dtype=np.float32),
            np.empty((5, B), dtype=np.float32),
            act,
            np.empty(B, dtype=np.int64),
        )
        f3 = np.empty((3, B), dtype=np.float32)
        weights_scratch = (
            np.empty((nK + 1, B), dtype=np.float32),
            np.empty((max(C - 1, 1), B), dtype=np.float32),
            f3[0],
            f3[1],
            np.empty(B, dtype=np.float32),
            np.empty(max(C - 1, 7), dtype=np.int64),
            f3[2],
        )
        M4, w0, P16 = np.empty((2, 4, 4)), np.empty((C, B)), np.empty(16 * B, dtype=np.float32)
        pair_scratch = (
            np.empty((14, B)),
            np.empty((2, B), dtype=np.int64),
            np.empty((14, B), dtype=np.float32),
            np.empty((2, B), dtype=np.int64),
        )
        refine_scratch = (
            np.empty((3, B)),
            np.empty((C, B)),
            S,
            wmax,
            np.empty((4 * C + 3, B), dtype=np.float32),
            M4,
        )
        for blk in range(task * TASK_BLOCKS, min(n_blocks, (task + 1) * TASK_BLOCKS)):
            n0 = blk * B
            nb_ = min(N, n0 + B) - n0
            if refine_only and und.shape[2] > 0:
                stored_block(kp, und, n0, nb_, pu, pv, xs, ys, m)
            else:
                gate_block(kp, n0, nb_, opts.gate, rig, pu, pv, pc, xs, ys, res, m)
                if und.shape[2] > 0:
                    store_block(xs, ys, m, n0, nb_, und)
            normal_block(xs, ys, m, rig, nb_, G)
            if refine_only:
                for j in range(nb_):
                    X[0, j] = (X_init[n0 + j, 0] - rig.center[0]) / rig.scale
                    X[1, j] = (X_init[n0 + j, 1] - rig.center[1]) / rig.scale
                    X[2, j] = (X_init[n0 + j, 2] - rig.center[2]) / rig.scale
                for c in range(C):
                    for j in range(nb_):
                        w[c, j] = wts[c, n0 + j] if m[c, j] > 0 else 0.0
                        w0[c, j] = w[c, j]  # the refined weights are these × the pixel weights
                refine_block(
                    G,
                    m,
                    pu,
                    pv,
                    rig,
                    opts.inv_sp2,
                    opts.refine_iters,
                    nb_,
                    X,
                    w,
                    w0,
                    homog,
                    refine_scratch,
                    res_out,
                    n0,
                )  # res_out: the first pass's residuals (read)
                output_block(X, w, m, n0, nb_, rig, out, s4)
                continue
            if robust and nK > 0:
                pairs_block(G, m, pa, pb, nb_, Q, qm, rig, homog, M4, P16, pair_scratch)
                weiszfeld_block(Q, qm, nb_, WEISZFELD_TOL_MM / rig.scale, y, weiszfeld_scratch)
                median_weights_block(Q, qm, y, m, pidx, nb_, rig.scale / opts.sigma_mm, w, weights_scratch)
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
            solve_block(G, w, m, nb_, X, S, wmax, rig, homog, M4)
            if robust and opts.refine_iters > 0:
                for c in range(C):
                    for j in range(nb_):
                        w0[c, j] = 1.0  # fixed σ_px: the pixel weights replace the published ones
                refine_block(
                    G,
                    m,
                    pu,
                    pv,
                    rig,
                    opts.inv_sp2,
                    opts.refine_iters,
                    nb_,
                    X,
                    w,
                    w0,
                    homog,
                    refine_scratch,
                    res_out[:, :, :0],
                    n0,
                )
            if res_out.shape[2] > 0:
                residual_block(X, pu, pv, m, rig, n0, nb_, res_out, s4)
            output_block(X, w, m, n0, nb_, rig, out, s4)
