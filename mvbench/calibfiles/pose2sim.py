"""Pose2Sim's TOML: one section per camera named after it, translations in metres, 4 distortion
terms (k1 k2 p1 p2), sections in file order."""

from __future__ import annotations

from pathlib import Path

import tomli_w

from mvbench import _atomic, validation
from mvbench.calibfiles._units import unit_scale
from mvbench.calibfiles.anipose import SECTION, camera_from_fields, section_of
from mvbench.camera import Rig
from mvbench.errors import InputError


def _camera_sections(data: dict) -> dict:
    return {k: v for k, v in data.items() if k != "metadata" and isinstance(v, dict) and "matrix" in v}


def looks_like(data: dict) -> bool:
    """True for Pose2Sim's variant: camera sections not named ``cam_N``, or no ``units`` and 4 terms."""
    cams = _camera_sections(data)
    if not cams:
        return False
    if any(not SECTION.match(k) for k in cams):
        return True
    units_given = "units" in data.get("metadata", {})
    return not units_given and all(len(v.get("distortions", [])) == 4 for v in cams.values())


def read(path: Path, data: dict) -> Rig:
    """The rig of ``path`` from its parsed TOML ``data``."""
    meta = dict(data.get("metadata", {}))
    units = str(meta.get("units", "m"))  # Pose2Sim's files are metres by definition
    scale = unit_scale(units, path)
    cams = [
        camera_from_fields(validation.check_camera_section(key, sec, path), scale)
        for key, sec in _camera_sections(data).items()
    ]
    if not cams:
        raise InputError(path, "no camera sections found")
    meta["units"] = "mm"
    rig = Rig(cams, metadata=meta)
    validation.check_rig_scale(rig, units, path)
    return rig


def write(rig: Rig, path: Path) -> None:
    doc = {}
    for cam in rig.cameras:
        if cam.fisheye:
            raise InputError(
                path, f"camera {cam.name} is a fisheye camera, which Pose2Sim's model cannot hold"
            )
        if cam.dist.size > 4 and any(abs(v) > 0 for v in cam.dist[4:]):
            raise InputError(
                path, f"camera {cam.name} uses k3+ distortion, which Pose2Sim's 4-term model cannot hold"
            )
        sec = section_of(cam, scale_from_mm=1e-3)
        sec["distortions"] = cam.dist[:4].tolist()
        doc[cam.name] = sec
    doc["metadata"] = {"adjusted": False, "error": float(rig.metadata.get("error", 0.0))}
    _atomic.write_text(path, tomli_w.dumps(doc))
