"""A calibration and a triangulated reference against the ground truth of a synthetic cohort (the
demo's steps 2 and 3).

The calibrated rig lives in its own world frame (a board pose fixes it), so the reference is first
moved onto the true world by the similarity that best maps the calibrated camera centres onto the
true ones; the errors are then plain 3D distances, mm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Float, Int

from mvbench.metrics import umeyama


def reference_errors_mm(
    ref_frames: Int[np.ndarray, " frames"],
    ref_points: Float[np.ndarray, "frames joints 3"],
    truth_frames: Int[np.ndarray, " truth_frames"],
    truth_points: Float[np.ndarray, "truth_frames joints 3"],
    centres: Float[np.ndarray, "cams 3"],
    true_centres: Float[np.ndarray, "cams 3"],
    joints: Int[np.ndarray, " k"],
) -> Float[np.ndarray, " n"]:
    """Distances, mm, of the reference's ``joints`` to the ground truth, after aligning.

    Args:
        ref_frames: sorted frame numbers of the reference.
        ref_points: reference points in the calibrated world, mm; NaN where not triangulated.
        truth_frames: sorted frame numbers with a ground truth (reference frames outside them are
            skipped).
        truth_points: ground-truth points in the true world, mm.
        centres: camera centres of the calibrated rig, mm (same camera order as ``true_centres``).
        true_centres: camera centres of the true rig, mm.
        joints: indices into the joint axis that are scored.

    Returns:
        One distance per finite reference point on a frame with a ground truth (NaN points dropped),
        frame-major then joint order.
    """
    sc, R, t = umeyama(centres, true_centres)
    fi = np.asarray(truth_frames)
    pos = np.clip(np.searchsorted(fi, ref_frames), 0, len(fi) - 1)
    hit = fi[pos] == ref_frames
    est = sc * ref_points[hit][:, joints] @ R.T + t
    e = np.linalg.norm(est - truth_points[pos[hit]][:, joints], axis=-1).ravel()
    return e[np.isfinite(e)]


def error_summary_mm(errors: Float[np.ndarray, " n"]) -> dict[str, float]:
    """``median_mm``, ``mean_mm`` and ``p95_mm`` (numpy's linear percentile) of finite ``errors``
    (NaN when there are none)."""
    e = np.asarray(errors, dtype=np.float64).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"median_mm": float("nan"), "mean_mm": float("nan"), "p95_mm": float("nan")}
    return {
        "median_mm": float(np.median(e)),
        "mean_mm": float(np.mean(e)),
        "p95_mm": float(np.percentile(e, 95)),
    }


def worst_camera(errors: Mapping[str, Float[np.ndarray, " cams"]], rms_px: float) -> dict[str, float]:
    """The worst camera of a rig's per-camera errors against the true rig.

    Args:
        errors: ``focal_rel``, ``rotation_deg`` and ``centre_mm`` per camera (what
            ``calib.compare.compare_rigs`` returns; other keys ignored).
        rms_px: the calibration's reprojection RMS, px (passed through).

    Returns:
        ``rms_px``, ``focal_pct`` (100 × the largest relative focal error), ``rotation_deg`` and
        ``centre_mm`` (largest over cameras).
    """
    return {
        "rms_px": float(rms_px),
        "focal_pct": 100 * float(np.max(errors["focal_rel"])),
        "rotation_deg": float(np.max(errors["rotation_deg"])),
        "centre_mm": float(np.max(errors["centre_mm"])),
    }


def worst_of(rows: Sequence[Mapping[str, float]], keys: Sequence[str]) -> dict[str, float]:
    """Per key, the largest value over ``rows`` (e.g. the worst camera over sessions)."""
    return {k: max(float(r[k]) for r in rows) for k in keys}
