"""Compare an estimated rig with the truth: focal, rotation and centre errors after a
similarity alignment of the camera centres (Umeyama, :func:`mvbench.metrics.umeyama`)."""

from __future__ import annotations

import numpy as np

from mvbench.camera import Rig
from mvbench.metrics import umeyama


def compare_rigs(estimate: Rig, truth: Rig) -> dict[str, np.ndarray]:
    """Per-camera errors of ``estimate`` against ``truth`` (same camera names and order).

    Returns:
        dict of ``[C]`` arrays: ``focal_rel`` (|f − f_true| / f_true, fx and fy worst),
        ``rotation_deg`` (angle of R_true R_est_aligned^T), ``centre_mm`` (after the
        similarity that best maps estimated centres onto true ones; with fewer than 3 cameras
        points 1 m along the optical axes join the centres); plus ``scale`` (scalar).
    """
    est = estimate.subset(truth.names)
    ce, ct = np.stack([c.center for c in est]), np.stack([c.center for c in truth])
    if len(ce) >= 3:
        s, Ra, ta = umeyama(ce, ct)
    else:  # two centres don't fix a rotation: add a point 1 m along each optical axis
        s, Ra, ta = umeyama(np.concatenate([ce, ce + 1000 * np.stack([c.R[2] for c in est])]),
                            np.concatenate([ct, ct + 1000 * np.stack([c.R[2] for c in truth])]))
    aligned = (s * (Ra @ ce.T)).T + ta
    # a world point X_true = s Ra X_est + ta, so camera rotation in true world: R_est Ra^T
    rot = []
    for e, t in zip(est, truth):
        dR = t.R @ (e.R @ Ra.T).T
        rot.append(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    fe = np.stack([[c.K[0, 0], c.K[1, 1]] for c in est])
    ft = np.stack([[c.K[0, 0], c.K[1, 1]] for c in truth])
    return {
        "focal_rel": np.abs(fe / ft - 1).max(1),
        "rotation_deg": np.array(rot),
        "centre_mm": np.linalg.norm(aligned - ct, axis=1),
        "scale": np.float64(s),
    }
