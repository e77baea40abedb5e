"""anipose-compatible TOML (DESIGN §4): ``[cam_N]`` sections ordered by the integer N.

aniposelib sorts sections as strings (cam_10 before cam_2); this reader sorts by the integer
suffix, so rigs of 11+ cameras keep their order.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import tomli_w

from mvbench import _atomic
from mvbench.calibfiles._toml import load_toml, unit_scale
from mvbench.errors import InputError

_SECTION = re.compile(r"^cam_(\d+)$")


def camera_from_section(name: str, sec: dict, scale_mm: float):
    from mvbench.camera import Camera

    missing = [k for k in ("matrix", "distortions", "rotation", "translation") if k not in sec]
    if missing:
        raise ValueError(f"section [{name}] lacks {', '.join(missing)}")
    fisheye = bool(sec.get("fisheye", False))
    if fisheye and len(sec["distortions"]) != 4:
        raise ValueError(f"section [{name}] is a fisheye camera but has {len(sec['distortions'])} distortion terms (needs k1 k2 k3 k4)")
    return Camera(
        name=str(sec.get("name", name)),
        size=tuple(sec.get("size", (0, 0))),
        K=np.asarray(sec["matrix"], dtype=np.float64),
        dist=np.asarray(sec["distortions"], dtype=np.float64),
        R=np.asarray(sec["rotation"], dtype=np.float64),
        t=np.asarray(sec["translation"], dtype=np.float64) * scale_mm,
        fisheye=fisheye,
    )


def read(path: Path):
    from mvbench.camera import Rig

    data = load_toml(path)
    meta = dict(data.get("metadata", {}))
    scale = unit_scale(str(meta.get("units", "mm")), path)
    sections = []
    for key, sec in data.items():
        m = _SECTION.match(key)
        if m and isinstance(sec, dict):
            sections.append((int(m.group(1)), key, sec))
    if not sections:
        raise InputError(path, "no [cam_N] sections found")
    sections.sort()
    cams = [camera_from_section(key, sec, scale) for _, key, sec in sections]
    meta["units"] = "mm"
    return Rig(cams, metadata=meta)


def section_of(cam, scale_from_mm: float = 1.0) -> dict:
    return {
        "name": cam.name,
        "size": [int(cam.size[0]), int(cam.size[1])],
        "matrix": cam.K.tolist(),
        "distortions": cam.dist.tolist(),
        "rotation": cam.rvec.tolist(),
        "translation": (cam.t * scale_from_mm).tolist(),
        "fisheye": bool(cam.fisheye),
    }


def write(rig, path: Path) -> None:
    doc = {f"cam_{i}": section_of(cam) for i, cam in enumerate(rig.cameras)}
    meta = {k: v for k, v in rig.metadata.items() if isinstance(v, (int, float, str, bool, list))}
    meta["units"] = "mm"
    doc["metadata"] = meta
    _atomic.write_text(path, tomli_w.dumps(doc))
