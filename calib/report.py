"""The calibration report: per-camera RMS, detections, image coverage and frames used."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path


@dataclasses.dataclass
class CameraReport:
    """One camera's numbers.

    Attributes:
        name: camera name.
        frames_searched: frames read and searched for the board.
        detections: frames with at least ``board.min_corners`` corners.
        partial_detections: frames where something board-like was seen but no corners came out.
        coverage: fraction of a 10 x 10 grid of image cells holding a detected corner.
        intrinsic_views: views chosen for ``cv2.calibrateCamera``.
        intrinsic_rms_px: RMS of ``cv2.calibrateCamera`` on those views.
        rms_px: final RMS reprojection error of this camera's corners (bundle inliers), px.
        observations: corners used in the bundle adjustment (0 for intrinsics-only).
        detectors: detector → views it found (``sb``, ``classic-scaled``, ``classic``, ``charuco``…).
        rejected: ``{"frame", "reason"}`` for board finds dropped before calibration (implausible
            grid, too few corners, blurred).
        dropped_views: ``{"frame", "rms_px", "reason"}`` for views dropped by the calibration.
        view_rms_px: frame → RMS of that view in the final solution.
        covered_area: share of the image inside the convex hull of every detected corner.
        corners_missed: image corners (``top-left``...) the board never came within 10 % of: the
            lens model is extrapolated there (:mod:`calib.quality`).
        region_rms_px: the final residuals' RMS per image region, rows top to bottom of columns left
            to right (3 x 3; None where a region holds no corner): the lens's quality across the field.
        region_points: corners per region, same layout.
        video_rotation_deg: the rotation a video's metadata asks players to apply (its frames are
            read turned so: the calibration is of the image as shown).
        from_behind_views: views of the board seen from behind (ChArUco: found mirrored;
            checkerboards: every view of a camera whose poses only agree with the others' that way).
    """

    name: str
    frames_searched: int
    detections: int
    partial_detections: int
    coverage: float
    intrinsic_views: int
    intrinsic_rms_px: float
    rms_px: float
    observations: int = 0
    detectors: dict = dataclasses.field(default_factory=dict)
    rejected: list = dataclasses.field(default_factory=list)
    dropped_views: list = dataclasses.field(default_factory=list)
    view_rms_px: dict = dataclasses.field(default_factory=dict)
    covered_area: float = 0.0
    corners_missed: list = dataclasses.field(default_factory=list)
    region_rms_px: list = dataclasses.field(default_factory=list)
    region_points: list = dataclasses.field(default_factory=list)
    video_rotation_deg: int = 0
    from_behind_views: int = 0


@dataclasses.dataclass
class CalibrationReport:
    """The whole calibration.

    Attributes:
        board: board spec. cameras: per-camera reports (rig order).
        rms_px: overall RMS reprojection error, px (= ``rig.metadata["error"]``).
        frames_used: frames contributing to the extrinsic bundle adjustment.
        shared_frames: frames seen by two or more cameras.
        world: ``"board"`` or ``"camera0"``; world_frame: the frame whose board pose defines the world.
        intrinsics_only: no extrinsics were computed. outliers: corners the bundle dropped.
        distortion: the distortion model. pattern: ChArUco pattern used (``legacy``/``new``).
        high_rms: cameras whose RMS is above the limit (kept with ``accept_high_rms``).
        warnings: what the user should look at (image corners never reached by the board...).

    The arrays the figures are drawn from ride along outside the JSON: ``detections``
    (:class:`calib.detect.Detections`), ``bundle`` (:class:`calib.bundle.BundleResult`, None for
    intrinsics only) and ``frames_bundled`` (frame index of each bundle frame).
    """

    board: str
    cameras: list[CameraReport]
    rms_px: float
    frames_used: int = 0
    shared_frames: int = 0
    world: str = "camera0"
    world_frame: int | None = None
    intrinsics_only: bool = False
    outliers: int = 0
    distortion: str = "k3"
    pattern: str | None = None
    high_rms: list = dataclasses.field(default_factory=list)
    warnings: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        self.detections = None
        self.bundle = None
        self.frames_bundled = None

    def to_dict(self) -> dict:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def save(self, path: str | Path) -> None:
        """Write the report as JSON, atomically."""
        from mvbench.io import write_text

        write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [
            f"board {self.board} ({self.distortion} distortion): RMS {self.rms_px:.3f} px, "
            f"{self.frames_used} frames used, {self.shared_frames} seen by ≥2 cameras"
        ]
        for c in self.cameras:
            dets = ", ".join(f"{k} {v}" for k, v in c.detectors.items())
            extra = f", {len(c.dropped_views)} view(s) dropped" if c.dropped_views else ""
            regions = [v for row in c.region_rms_px for v in row if v is not None]
            worst = f", worst image region {max(regions):.2f} px" if regions else ""
            lines.append(
                f"  {c.name}: {c.detections}/{c.frames_searched} frames with the board ({dets}), "
                f"coverage {100 * c.coverage:.0f}% ({100 * c.covered_area:.0f}% of the image), "
                f"RMS {c.rms_px:.3f} px{worst}{extra}"
                + ("  [above the RMS limit]" if c.name in self.high_rms else "")
            )
        return "\n".join(lines)


def _plain(v):
    """JSON-ready copy (dataclasses, numpy scalars, int dict keys)."""
    if dataclasses.is_dataclass(v):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if hasattr(v, "item") and callable(v.item):
        v = v.item()
    if isinstance(v, float) and v != v:  # NaN: JSON has no such number
        return None
    return v
