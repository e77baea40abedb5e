"""anipose-compatible TOML: ``[cam_N]`` sections ordered by the integer N.

aniposelib sorts sections as strings (cam_10 before cam_2); this reader sorts by the integer
suffix, so rigs of 11+ cameras keep their order.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import tomli_w

from mvbench import _atomic, validation
from mvbench.calibfiles._units import unit_scale
from mvbench.camera import Camera, Rig
from mvbench.errors import InputError

SECTION = re.compile(r"^cam_(\d+)$")


def camera_from_fields(f: dict, scale_mm: float) -> Camera:
    """The :class:`~mvbench.camera.Camera` of one section's checked fields (what
    :func:`mvbench.validation.check_camera_section` returns), the translation scaled to mm."""
    return Camera(
        name=f["name"],
        size=f["size"],
        K=f["K"],
        dist=f["dist"],
        R=f["R"],
        t=f["t"] * scale_mm,
        fisheye=f["fisheye"],
    )


def read(path: Path, data: dict, default_units: str | None = None) -> Rig:
    """The rig of ``path`` from its parsed TOML ``data``; a file without ``[metadata] units`` is
    read in ``default_units`` when given (a format that fixes them), else in the units its rig's
    scale allows."""
    meta = dict(data.get("metadata", {}))
    sections = []
    for key, sec in data.items():
        m = SECTION.match(key)
        if m and isinstance(sec, dict):
            sections.append((int(m.group(1)), key, sec))
    if not sections:
        raise InputError(path, "no [cam_N] sections found")
    sections.sort()
    # every camera's fields first, then the file-wide units
    fields = [validation.check_camera_section(key, sec, path) for _, key, sec in sections]
    if "units" in meta:
        units = str(meta["units"])
    elif default_units is not None:
        units = default_units
    else:  # aniposelib writes no units line: decided by the rig's scale, never by a silent default
        as_read = [camera_from_fields(f, 1.0) for f in fields]
        units = validation.infer_translation_units(np.stack([c.center for c in as_read]), path)
    scale = unit_scale(units, path)
    cams = [camera_from_fields(f, scale) for f in fields]
    meta["units"] = "mm"
    rig = Rig(cams, metadata=meta)
    validation.check_rig_scale(rig, units, path)
    return rig


def section_of(cam: Camera, scale_from_mm: float = 1.0) -> dict:
    return {
        "name": cam.name,
        "size": [int(cam.size[0]), int(cam.size[1])],
        "matrix": cam.K.tolist(),
        "distortions": cam.dist.tolist(),
        "rotation": cam.rvec.tolist(),
        "translation": (cam.t * scale_from_mm).tolist(),
        "fisheye": bool(cam.fisheye),
    }


def write(rig: Rig, path: Path) -> None:
    doc = {f"cam_{i}": section_of(cam) for i, cam in enumerate(rig.cameras)}
    meta = {k: v for k, v in rig.metadata.items() if isinstance(v, (int, float, str, bool, list))}
    meta["units"] = "mm"
    doc["metadata"] = meta
    _atomic.write_text(path, tomli_w.dumps(doc))
