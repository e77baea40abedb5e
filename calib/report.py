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

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def save(self, path: str | Path) -> None:
        """Write the report as JSON, atomically."""
        from mvbench._atomic import write_text

        write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [f"board {self.board}: RMS {self.rms_px:.3f} px, {self.frames_used} frames used, "
                 f"{self.shared_frames} seen by ≥2 cameras"]
        for c in self.cameras:
            lines.append(f"  {c.name}: {c.detections}/{c.frames_searched} frames with the board, "
                         f"coverage {100 * c.coverage:.0f}%, RMS {c.rms_px:.3f} px")
        return "\n".join(lines)
