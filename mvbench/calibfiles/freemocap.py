"""FreeMoCap's ``*_camera_calibration.toml``: anipose's ``[cam_N]`` sections (its calibration is
aniposelib's) with FreeMoCap's ``[metadata]`` (``charuco_square_size``, ``charuco_board_object``,
``date_time_calibrated``...), translations in **millimetres** (FreeMoCap gives the board's square
in mm; a reader that takes anipose files as metres would put these cameras kilometres apart).

Written as the anipose TOML, which FreeMoCap reads (its loader ignores ``units``).
"""

from __future__ import annotations

from pathlib import Path

from mvbench.calibfiles import anipose
from mvbench.camera import Rig

#: metadata keys that only FreeMoCap writes
MARKERS = ("charuco_square_size", "charuco_board_object", "date_time_calibrated", "path_to_recorded_videos")


def looks_like(data: dict) -> bool:
    meta = data.get("metadata", {})
    return (
        isinstance(meta, dict)
        and any(k in meta for k in MARKERS)
        and any(anipose.SECTION.match(k) for k in data)
    )


def read(path: Path, data: dict) -> Rig:
    return anipose.read(path, data, default_units="mm")


def write(rig: Rig, path: Path) -> None:
    anipose.write(rig, path)
