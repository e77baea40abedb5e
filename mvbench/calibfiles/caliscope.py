"""caliscope's ``camera_array.toml``: one ``[cameras.<cam_id>]`` table per camera.

Fields: ``size`` ``[w, h]``, ``matrix`` 3×3, ``distortions`` (k1 k2 p1 p2 k3; the 4 fisheye terms
when ``fisheye = true``), ``rotation`` (world → camera, a Rodrigues vector, or a 3×3 matrix in
files of older versions), ``translation`` (metres), ``ignore`` (cameras left out), ``rotation_count``
(quarter turns caliscope applies when it *shows* the frames; the calibration is of the frames as
recorded, as caliscope's own anipose export writes it, so it is not applied). Cameras are named
``cam_<cam_id>``, as that export names them. A camera without ``rotation``/``translation`` has not
been posed: it is left out when others are posed (with a warning), and a file of unposed cameras
only is read as an intrinsics-only rig.
"""

from __future__ import annotations

import sys
from pathlib import Path

import tomli_w

from mvbench import _atomic, validation
from mvbench.camera import Camera, Rig
from mvbench.errors import InputError


def looks_like(data: dict) -> bool:
    cams = data.get("cameras")
    return (
        isinstance(cams, dict)
        and bool(cams)
        and all(isinstance(v, dict) for v in cams.values())
        and any("matrix" in v for v in cams.values())
    )


def read(path: Path, data: dict) -> Rig:
    """The rig of ``path`` from its parsed TOML ``data``."""
    if not looks_like(data):
        raise InputError(path, "not a caliscope camera array (no [cameras.N] tables with a matrix)")
    entries = []
    for key, sec in data["cameras"].items():
        try:
            cam_id = int(sec.get("cam_id", key))
        except (TypeError, ValueError):
            raise InputError(path, f"[cameras.{key}]: cam_id must be a whole number") from None
        if sec.get("ignore", False) is True:
            continue
        entries.append((cam_id, key, sec))
    if not entries:
        raise InputError(path, "every camera is marked ignore = true")
    entries.sort()
    posed = [e for e in entries if e[2].get("rotation") is not None and e[2].get("translation") is not None]
    if posed and len(posed) < len(entries):
        left = [f"cam_{i}" for i, _, s in entries if (i, _, s) not in posed]
        print(
            f"mvbench: warning: {path}: camera(s) {', '.join(left)} have no pose (not calibrated into the array); "
            "left out",
            file=sys.stderr,
        )
        entries = posed
    cams = []
    for cam_id, key, sec in entries:
        where = f"[cameras.{key}]"
        sec = dict(
            sec,
            rotation=sec.get("rotation", [0.0, 0.0, 0.0]),
            translation=sec.get("translation", [0.0, 0.0, 0.0]),
            name=f"cam_{cam_id}",
        )
        f = validation.check_camera_section(where, sec, path)
        cams.append(
            Camera(f["name"], f["size"], f["K"], f["dist"], f["R"], f["t"] * 1000.0, fisheye=f["fisheye"])
        )
    rig = Rig(cams, metadata={"units": "mm", "converted_from": "caliscope"})
    validation.check_rig_scale(rig, "m", path)
    return rig


def write(rig: Rig, path: Path) -> None:
    import re

    ids = [int(m[-1]) if (m := re.findall(r"\d+", c.name)) else None for c in rig.cameras]
    if None in ids or len(set(ids)) != len(ids):
        ids = list(range(len(rig.cameras)))
    doc = {"cameras": {}}
    for cam_id, cam in zip(ids, rig.cameras):
        doc["cameras"][str(cam_id)] = {
            "cam_id": int(cam_id),
            "size": [int(cam.size[0]), int(cam.size[1])],
            "rotation_count": 0,
            "matrix": cam.K.tolist(),
            "distortions": cam.dist.tolist(),
            "rotation": cam.rvec.tolist(),
            "translation": (cam.t / 1000.0).tolist(),
            "fisheye": bool(cam.fisheye),
            "ignore": False,
        }
    _atomic.write_text(path, tomli_w.dumps(doc))
