"""The last stage: points back to world mm, NaN where not solved, weights and 3D confidences."""

from __future__ import annotations

import numba as nb
import numpy as np

from mvbench.triangulation._kernels._common import OPT


@nb.njit(**OPT)
def output_block(X, w, m, n0, nb_, rig, out, T):
    """Write the block's points (world mm; NaN with fewer than 2 usable detections or a singular
    system), final weights, usable counts and 3D confidences Σw²/Σw into ``out`` (:class:`Outputs`)
    (loops over the points, so they vectorise). Scratch ``T [4, B]``."""
    C = m.shape[0]
    center, scale = rig.center, rig.scale
    X_out, w_out, ncam_out, conf_out = out.points, out.weights, out.n_cameras, out.confidence
    for j in range(nb_):
        T[0, j] = T[2, j] = T[3, j] = 0.0
    for c in range(C):
        for j in range(nb_):
            T[0, j] += 1.0 if m[c, j] > 0 else 0.0
    for j in range(nb_):
        good = (T[0, j] >= 2) & (abs(X[0, j]) < np.inf) & (abs(X[1, j]) < np.inf) & (abs(X[2, j]) < np.inf)
        T[1, j] = 1.0 if good else 0.0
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
