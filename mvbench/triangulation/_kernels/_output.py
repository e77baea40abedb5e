"""The last stage: points back to world mm, NaN where not solved or behind a camera that weighs in
its solve, weights and 3D confidences."""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench._numba import OPT

# a camera whose weight in the final solve is below this share of the point's heaviest camera's
# does not vote on the point's side or field of view (relative: the solve is invariant to the
# weights' scale)
CHEIRALITY_MIN_WEIGHT = 1e-3
# a point whose normalised radius in a camera that weighs in exceeds this many times the radius of
# the camera's image border (undistorted) is outside anything that camera's detection can show
FOV_FACTOR = 2.0


@nb.njit(**OPT)
def output_block(X, w, m, n0, nb_, rig, out, T):
    """Write the block's points (world mm), final weights, usable counts and 3D confidences
    Σw²/Σw into ``out`` (:class:`Outputs`); loops over the points, so they vectorise. Scratch
    ``T [4, B]``.

    A point is NaN (weights 0, confidence NaN) with fewer than 2 usable detections, a singular
    system, or when a camera whose weight is ≥ ``CHEIRALITY_MIN_WEIGHT`` times the point's largest
    weight (relative, so a point whose every camera the published weights turned down — all pair
    points > ~400 mm apart — is checked like any other) cannot have seen it: the point is behind
    the camera (depth ``R₃·X' + t'₃ ≤ 0`` in the scaled frame, the world depth ÷ scale) or far
    outside its field of view (normalised radius² > ``fov2``: ``FOV_FACTOR`` × the radius of the
    undistorted image border, squared). The homogeneous DLT minimises an algebraic error under
    ``‖X‖ = 1``: with two inconsistent views (detections that disagree, nearly parallel rays) its
    minimiser can land behind the cameras, near infinity or a few mm in front of one camera, and
    projecting it gives reprojection errors of 10⁶–10¹³ px (the distortion polynomial far outside
    the image) that swamp every mean. A detection in the image cannot show such a point, so it is
    no answer: it is counted as failed (a GC miss), with ``n_cameras`` kept so it reads as
    degenerate rather than as "< 2 cameras"."""
    C = m.shape[0]
    center, scale, R, ts, fov2 = rig.center, rig.scale, rig.R, rig.ts, rig.fov2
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
    for c in range(C):  # unseen by a camera that weighs in (NaN points fail the comparisons)
        r00, r01, r02, r10, r11, r12 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2], R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22, t0, t1, t2, f2 = (
            R[c, 2, 0],
            R[c, 2, 1],
            R[c, 2, 2],
            ts[c, 0],
            ts[c, 1],
            ts[c, 2],
            fov2[c],
        )
        for j in range(nb_):
            xc = r00 * X[0, j] + r01 * X[1, j] + r02 * X[2, j] + t0
            yc = r10 * X[0, j] + r11 * X[1, j] + r12 * X[2, j] + t1
            depth = r20 * X[0, j] + r21 * X[1, j] + r22 * X[2, j] + t2
            unseen = (depth <= 0.0) | (xc * xc + yc * yc > f2 * depth * depth)
            votes = (m[c, j] > 0) & (w[c, j] > 0.0) & (w[c, j] >= T[2, j])
            T[1, j] = 0.0 if unseen & votes else T[1, j]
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
