"""Per-camera diagnostics of a triangulation: how well each camera agrees with the 3D points.

A camera whose calibration disagrees with the detections shows up as a reprojection residual with a
consistent sign (a bias) far beyond the other cameras'; this is the line a researcher needs before
trusting a reference (and the reason a fixed-σ pixel refinement would silently drop that camera).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from jaxtyping import Float

from mvbench.camera import Rig
from mvbench.triangulation._params import TriangulationParams
from mvbench.triangulation._triangulate import Triangulation

DOWNWEIGHTED = 0.5  # a usable detection whose final weight is below this counts as down-weighted
BIAS_FLOOR_PX = 5.0  # a camera is flagged only when its bias is at least this …
BIAS_RATIO = 3.0  # … and this many times the median bias of the other cameras
# the cheap screen before the leave-one-out test (suspect_cameras): half the floor, half the ratio
SUSPECT_FLOOR_PX, SUSPECT_RATIO = BIAS_FLOOR_PX / 2, BIAS_RATIO / 2
SCREEN_POINTS = 3000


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

    COLUMNS = (
        "camera",
        "n_detections",
        "n_gated",
        "n_used",
        "mean_error_px",
        "median_error_px",
        "bias_x_px",
        "bias_y_px",
        "median_bias_px",
        "loo_bias_px",
        "rest_bias_px",
        "mean_weight",
        "share_downweighted",
        "sigma_px",
    )

    def rows(self) -> list[tuple]:
        """One tuple per camera in the order of ``COLUMNS``."""
        return [
            (self.names[c],) + tuple(getattr(self, k)[c] for k in self.COLUMNS[1:])
            for c in range(len(self.names))
        ]

    def biased_cameras(self) -> list[int]:
        """Cameras that disagree with the rest of the rig: leave-one-out bias ≥ ``BIAS_FLOOR_PX``
        and ≥ ``BIAS_RATIO`` × the bias the remaining cameras show among themselves without it."""
        b, rest = self.loo_bias_px, self.rest_bias_px
        ok = np.isfinite(b) & np.isfinite(rest)
        return [c for c in range(len(b)) if ok[c] and b[c] >= BIAS_FLOOR_PX and b[c] >= BIAS_RATIO * rest[c]]

    def bias_warnings(self) -> list[tuple[str, str]]:
        """``(camera, line)`` for each of :meth:`biased_cameras`: the warning ``mvbench triangulate``
        prints and ``mvbench evaluate`` lists (a camera with wrong or swapped extrinsics)."""
        return [
            (
                self.names[c],
                f"camera {self.names[c]}: residuals biased by {self.loo_bias_px[c]:.1f} px against "
                f"the other cameras' points (which agree among themselves to "
                f"{self.rest_bias_px[c]:.1f} px) — its calibration disagrees with the detections; "
                f"consider recalibrating it",
            )
            for c in self.biased_cameras()
        ]


def _residuals(
    rig: Rig, kp: np.ndarray, points: np.ndarray, conf_gate: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(r [C, N, 2] detection − reprojection, usable [C, N], used [C, N])``."""
    C = len(rig)
    with np.errstate(all="ignore"):
        r = kp[..., :2] - rig.project(points).reshape(C, -1, 2)
    finite = np.isfinite(kp[..., :2]).all(-1)
    conf = kp[..., 2]
    usable = finite & np.isfinite(conf) & (conf >= conf_gate)
    return r, usable, usable & np.isfinite(r).all(-1)


def suspect_cameras(
    rig: Rig,
    keypoints: Float[np.ndarray, "cams *batch 3"],
    tri: Triangulation,
    conf_gate: float = TriangulationParams.conf_gate,
) -> list[int]:
    """A cheap screen for :meth:`CameraDiagnostics.biased_cameras`: the cameras whose median residual
    against ``tri`` is at least ``SUSPECT_FLOOR_PX`` and ``SUSPECT_RATIO`` × the median of the other
    cameras' (half the leave-one-out test's floor and ratio: a camera biased against the others
    shows, less, against the points it helped make). Only these need the leave-one-out
    triangulations (``camera_diagnostics(..., leave_one_out=...)``), which cost C robust solves. A
    median needs no more than ``SCREEN_POINTS`` evenly spaced points per camera."""
    C = len(rig)
    kp = np.asarray(keypoints).reshape(C, -1, 3)
    pts = np.asarray(tri.points).reshape(-1, 3)
    if pts.shape[0] > SCREEN_POINTS:
        pick = np.linspace(0, pts.shape[0] - 1, SCREEN_POINTS).astype(np.int64)
        kp, pts = kp[:, pick], pts[pick]
    r, _, used = _residuals(rig, kp.astype(np.float64), pts.astype(np.float64), conf_gate)
    med = np.array(
        [np.median(np.linalg.norm(r[c][used[c]], axis=-1)) if used[c].any() else np.nan for c in range(C)]
    )
    out = []
    for c in range(C):
        rest = np.delete(med, c)
        if np.isfinite(med[c]) and np.isfinite(rest).any():
            typical = np.nanmedian(rest)
            if med[c] >= SUSPECT_FLOOR_PX and med[c] >= SUSPECT_RATIO * typical:
                out.append(c)
    return out


def camera_diagnostics(
    rig: Rig,
    keypoints: Float[np.ndarray, "cams *batch 3"],
    tri: Triangulation,
    conf_gate: float = TriangulationParams.conf_gate,
    leave_one_out: Sequence[int] | None = None,
) -> CameraDiagnostics:
    """Per-camera diagnostics of ``tri`` (a :class:`~mvbench.triangulation.Triangulation` of
    ``keypoints [C, *S, 3]`` across ``rig``), reprojecting through the full distortion model.

    NaN points and unusable detections (NaN, below ``conf_gate``) drop out of the error statistics.
    ``leave_one_out``: the cameras whose leave-one-out bias is computed (one robust triangulation
    each; default all; the others' ``loo_bias_px`` is NaN: never flagged).
    """
    C = len(rig)
    kp = np.asarray(keypoints, dtype=np.float64).reshape(C, -1, 3)
    pts = np.asarray(tri.points, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(tri.weights, dtype=np.float64).reshape(C, -1)
    r, usable, used = _residuals(rig, kp, pts, conf_gate)
    finite = np.isfinite(kp[..., :2]).all(-1)
    e = np.linalg.norm(np.where(used[..., None], r, 0.0), axis=-1)
    n_used = used.sum(1)

    def per_cam(fn, values):
        return np.array([fn(values[c][used[c]]) if n_used[c] else np.nan for c in range(C)])

    med_bias = np.array(
        [np.linalg.norm(np.median(r[c][used[c]], axis=0)) if n_used[c] else np.nan for c in range(C)]
    )
    loo, rest = np.full(C, np.nan), np.full(C, np.nan)
    if C >= 3:
        from mvbench.triangulation._triangulate import triangulate

        for c in range(C) if leave_one_out is None else sorted(set(leave_one_out)):
            # one triangulation of all points (vectorised) per camera, that camera left out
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
        names=list(rig.names),
        n_detections=finite.sum(1),
        n_gated=(finite & ~usable).sum(1),
        n_used=n_used,
        mean_error_px=per_cam(np.mean, e),
        median_error_px=per_cam(np.median, e),
        bias_x_px=per_cam(np.mean, r[..., 0]),
        bias_y_px=per_cam(np.mean, r[..., 1]),
        median_bias_px=med_bias,
        loo_bias_px=loo,
        rest_bias_px=rest,
        mean_weight=per_cam(np.mean, w),
        share_downweighted=per_cam(lambda v: np.mean(v < DOWNWEIGHTED), w),
        sigma_px=sig,
    )
