"""Per-camera diagnostics of a triangulation: how well each camera agrees with the 3D points.

A camera whose calibration disagrees with the detections shows up as a reprojection residual with a
consistent sign (a bias) far beyond the other cameras'; this is the line a researcher needs before
trusting a reference (and the reason a fixed-σ pixel refinement would silently drop that camera).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from mvbench.camera import Rig
from mvbench.triangulation._triangulate import Triangulation

DOWNWEIGHTED = 0.5  # a usable detection whose final weight is below this counts as down-weighted
BIAS_FLOOR_PX = 5.0  # a camera is flagged only when its bias is at least this …
BIAS_RATIO = 3.0  # … and this many times the median bias of the other cameras


@dataclasses.dataclass
class CameraDiagnostics:
    """Per-camera statistics, arrays ``[C]``.

    Attributes:
        names: camera names.
        n_detections: detections with finite coordinates.
        n_gated: of those, removed by the confidence gate.
        n_used: usable detections (passed the gate) whose point was triangulated.
        mean_error_px, median_error_px: reprojection error of the used detections (NaN if none).
        bias_x_px, bias_y_px: mean signed residual (detection − reprojection) of the used ones.
        median_bias_px: length of the median signed residual vector (robust to outliers).
        loo_bias_px: the same against the points triangulated *without* this camera (published
            method; NaN with fewer than 3 cameras): a camera whose calibration disagrees with the
            others stands out here, where its own pull on the points does not hide it.
        rest_bias_px: median over the *other* cameras of their median-bias length against those
            same points: how well the rest agrees among itself once this camera is left out.
        mean_weight: mean final weight of the used detections.
        share_downweighted: share of the used detections with a final weight < ``DOWNWEIGHTED``.
        sigma_px: the refinement's pixel scale per camera (NaN without refinement).
    """

    names: list
    n_detections: np.ndarray
    n_gated: np.ndarray
    n_used: np.ndarray
    mean_error_px: np.ndarray
    median_error_px: np.ndarray
    bias_x_px: np.ndarray
    bias_y_px: np.ndarray
    median_bias_px: np.ndarray
    loo_bias_px: np.ndarray
    rest_bias_px: np.ndarray
    mean_weight: np.ndarray
    share_downweighted: np.ndarray
    sigma_px: np.ndarray

    COLUMNS = ("camera", "n_detections", "n_gated", "n_used", "mean_error_px", "median_error_px", "bias_x_px",
               "bias_y_px", "median_bias_px", "loo_bias_px", "rest_bias_px", "mean_weight", "share_downweighted", "sigma_px")

    def rows(self) -> list[tuple]:
        """One tuple per camera in the order of ``COLUMNS``."""
        return [(self.names[c],) + tuple(getattr(self, k)[c] for k in self.COLUMNS[1:]) for c in range(len(self.names))]

    def biased_cameras(self) -> list[int]:
        """Cameras that disagree with the rest of the rig: leave-one-out bias ≥ ``BIAS_FLOOR_PX``
        and ≥ ``BIAS_RATIO`` × the bias the remaining cameras show among themselves without it."""
        b, rest = self.loo_bias_px, self.rest_bias_px
        ok = np.isfinite(b) & np.isfinite(rest)
        return [c for c in range(len(b)) if ok[c] and b[c] >= BIAS_FLOOR_PX and b[c] >= BIAS_RATIO * rest[c]]

    def bias_warnings(self) -> list[tuple[str, str]]:
        """``(camera, line)`` for each of :meth:`biased_cameras`: the warning ``mvbench triangulate``
        prints and ``mvbench evaluate`` lists (a camera with wrong or swapped extrinsics)."""
        return [(self.names[c], f"camera {self.names[c]}: residuals biased by {self.loo_bias_px[c]:.1f} px against "
                                f"the other cameras' points (which agree among themselves to "
                                f"{self.rest_bias_px[c]:.1f} px) — its calibration disagrees with the detections; "
                                f"consider recalibrating it") for c in self.biased_cameras()]


def camera_diagnostics(rig: Rig, keypoints: Float[np.ndarray, "cams *batch 3"], tri: Triangulation,
                       conf_gate: float = 0.5) -> CameraDiagnostics:
    """Per-camera diagnostics of ``tri`` (a :class:`~mvbench.triangulation.Triangulation` of
    ``keypoints [C, *S, 3]`` across ``rig``), reprojecting through the full distortion model.

    NaN points and unusable detections (NaN, below ``conf_gate``) drop out of the error statistics.
    """
    C = len(rig)
    kp = np.asarray(keypoints, dtype=np.float64).reshape(C, -1, 3)
    pts = np.asarray(tri.points, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(tri.weights, dtype=np.float64).reshape(C, -1)
    with np.errstate(all="ignore"):
        r = kp[..., :2] - rig.project(pts).reshape(C, -1, 2)
    finite = np.isfinite(kp[..., :2]).all(-1)
    conf = kp[..., 2]
    usable = finite & np.isfinite(conf) & (conf >= conf_gate)
    used = usable & np.isfinite(r).all(-1)
    e = np.linalg.norm(np.where(used[..., None], r, 0.0), axis=-1)
    n_used = used.sum(1)

    def per_cam(fn, values):
        return np.array([fn(values[c][used[c]]) if n_used[c] else np.nan for c in range(C)])

    med_bias = np.array([np.linalg.norm(np.median(r[c][used[c]], axis=0)) if n_used[c] else np.nan
                         for c in range(C)])
    loo, rest = np.full(C, np.nan), np.full(C, np.nan)
    if C >= 3:
        from mvbench.triangulation._triangulate import triangulate

        for c in range(C):  # C triangulations of all points (vectorised), one camera left out each time
            kq = kp.copy()
            kq[c, :, 2] = 0.0
            with np.errstate(all="ignore"):
                rc = kp[..., :2] - rig.project(triangulate(rig, kq, conf_gate=conf_gate).points)
            bias = np.full(C, np.nan)
            for d in range(C):
                ok = usable[d] & np.isfinite(rc[d]).all(-1)
                bias[d] = np.linalg.norm(np.median(rc[d][ok], axis=0)) if ok.any() else np.nan
            loo[c] = bias[c]
            rest[c] = np.nanmedian(np.delete(bias, c)) if np.isfinite(np.delete(bias, c)).any() else np.nan
    sig = np.full(C, np.nan) if tri.sigma_px is None else np.asarray(tri.sigma_px, dtype=np.float64)
    return CameraDiagnostics(
        names=list(rig.names), n_detections=finite.sum(1), n_gated=(finite & ~usable).sum(1), n_used=n_used,
        mean_error_px=per_cam(np.mean, e), median_error_px=per_cam(np.median, e),
        bias_x_px=per_cam(np.mean, r[..., 0]), bias_y_px=per_cam(np.mean, r[..., 1]), median_bias_px=med_bias, loo_bias_px=loo, rest_bias_px=rest,
        mean_weight=per_cam(np.mean, w), share_downweighted=per_cam(lambda v: np.mean(v < DOWNWEIGHTED), w),
        sigma_px=sig)
