"""The last stage: points back to world mm, NaN where not solved or behind a camera that weighs in
its solve, weights and 3D confidences."""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench.triangulation._kernels._common import OPT

# a camera whose weight in the final solve is below this share of the point's heaviest camera's
# does not vote on the point's side (relative: the solve is invariant to the weights' scale)
CHEIRALITY_MIN_WEIGHT = 1e-3


@nb.njit(**OPT)
def output_block(X, w, m, n0, nb_, rig, out, T):
    """Write the block's points (world mm), final weights, usable counts and 3D confidences
    Σw²/Σw into ``out`` (:class:`Outputs`); loops over the points, so they vectorise. Scratch
    ``T [4, B]``.

    A point is NaN (weights 0, confidence NaN) with fewer than 2 usable detections, a singular
    system, or when it lies behind a camera whose weight is ≥ ``CHEIRALITY_MIN_WEIGHT`` times the
    point's largest weight (depth ``R₃·X' + t'₃ ≤ 0`` in the scaled frame, the world depth ÷
    scale; relative, so a point whose every camera the published weights turned down — all pair
    points > ~400 mm apart — is checked like any other). The homogeneous DLT
    minimises an algebraic error under ``‖X‖ = 1``: with two inconsistent views (detections that
    disagree, nearly parallel rays) its minimiser can land behind the cameras or near infinity, and
    projecting it gives reprojection errors of 10⁶–10¹¹ px that swamp every mean. A detection
    cannot see a point behind its camera, so such a point is no answer: it is counted as failed (a
    GC miss), with ``n_cameras`` kept so it reads as degenerate rather than as "< 2 cameras"."""
    C = m.shape[0]
    center, scale, R, ts = rig.center, rig.scale, rig.R, rig.ts
    X_out, w_out, ncam_out, conf_out = out.points, out.weights, out.n_cameras, out.confidence
    for j in range(nb_):
        T[0, j] = T[2, j] = T[3, j] = 0.0
    for c in range(C):
        for j in range(nb_):
            T[0, j] += 1.0 if m[c, j] > 0 else 0.0
    for j in range(nb_):
        good = (T[0, j] >= 2) & (abs(X[0, j]) < np.inf) & (abs(X[1, j]) < np.inf) & (abs(X[2, j]) < np.inf)
        T[1, j] = 1.0 if good else 0.0
    for c in range(C):  # the point's largest usable weight (T[2] is free until the sums below)
        for j in range(nb_):
            q = w[c, j] if m[c, j] > 0 else 0.0
            T[2, j] = max(T[2, j], q)
    for j in range(nb_):
        T[2, j] *= CHEIRALITY_MIN_WEIGHT
    for c in range(C):  # cheirality: behind a camera that weighs in (NaN points fail the comparison)
        r0, r1, r2, t2 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2], ts[c, 2]
        for j in range(nb_):
            depth = r0 * X[0, j] + r1 * X[1, j] + r2 * X[2, j] + t2
            behind = (depth <= 0.0) & (m[c, j] > 0) & (w[c, j] > 0.0) & (w[c, j] >= T[2, j])
            T[1, j] = 0.0 if behind else T[1, j]
    for j in range(nb_):
        T[2, j] = 0.0
    for j in range(nb_):
        good = T[1, j] > 0
        ncam_out[n0 + j] = np.int64(T[0, j])
        Y0, Y1, Y2 = X[0, j] * scale + center[0], X[1, j] * scale + center[1], X[2, j] * scale + center[2]
        X_out[n0 + j, 0] = Y0 if good else np.nan  # computed before the selects (VECTORISE_NOTE)
        X_out[n0 + j, 1] = Y1 if good else np.nan
        X_out[n0 + j, 2] = Y2 if good else np.nan
    for c in range(C):
        for j in range(nb_):
            q = w[c, j] if (T[1, j] > 0) & (m[c, j] > 0) else 0.0
            w_out[c, n0 + j] = q
            T[2, j] += q
            T[3, j] += q * q
    for j in range(nb_):
        q = T[3, j] / T[2, j]
        conf_out[n0 + j] = q if T[1, j] > 0 else np.nan
