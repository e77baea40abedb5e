"""Qualisys Track Manager's calibration export (``.qca.txt``, XML), read as Pose2Sim converts it.

Per ``<camera>`` (video cameras only: ``model`` holding "video", or "none" as converters write it;
named by ``serial``, in natural order): the image is the ``fov_video`` window
(``right − left + 1`` × ``bottom − top + 1`` px); ``focalLengthU/V`` and ``centerPointU/V`` are in
QTM's sub-pixels, 1/64 px, the centre measured on the full sensor (so the window's ``left``/``top``
are subtracted); ``radialDistortion1..3`` and ``tangentalDistortion1..2`` are OpenCV's k1 k2 k3 p1
p2 (dimensionless: Pose2Sim's converter divides them by 64 as well, which makes its lenses 64
times too weak — ``mvbench calibration compare`` shows it on Pose2Sim's own demo). ``<transform>``
is the camera's position ``x y z`` (mm) and orientation ``r11..r33``, for a camera frame whose y
points up and z backwards: the world → camera rotation of the OpenCV frame is
``diag(1, −1, −1) · [[r11 r12 r13] [r21 r22 r23] [r31 r32 r33]]``.

Written as well (``format="qualisys"``): one camera per rig camera, model ``none``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mvbench import validation
from mvbench.calibfiles._xml import converted_rig, number, write_xml
from mvbench.camera import Camera, Rig
from mvbench.errors import InputError

SUBPIXELS = 64.0  # QTM's intrinsics are in 1/64 px
FLIP = np.diag([1.0, -1.0, -1.0])  # QTM's camera frame (y up, looking along −z) → OpenCV's


def looks_like(root: ET.Element) -> bool:
    return root.tag == "calibration" and root.find("cameras/camera") is not None


def _is_video(model: str) -> bool:
    m = model.lower()
    return "video" in m or m == "none"


def read(path: Path, root: ET.Element) -> Rig:
    """The rig of ``path`` from its parsed XML ``root``."""
    if not looks_like(root):
        raise InputError(path, "not a Qualisys calibration (no <calibration><cameras><camera> elements)")
    all_cams = root.findall("cameras/camera")
    cams = [c for c in all_cams if _is_video(c.get("model", ""))]
    if not cams:
        models = sorted({c.get("model", "?") for c in all_cams})
        raise InputError(
            path,
            f"no video camera among the {len(all_cams)} cameras (models: {', '.join(models)}); "
            "export the calibration with the video cameras included",
        )
    out = []
    for c in cams:
        name = c.get("serial") or f"cam_{len(out) + 1:02d}"
        what = f"camera {name}"
        fov, intr, tr = c.find("fov_video"), c.find("intrinsic"), c.find("transform")
        if fov is None or intr is None or tr is None:
            raise InputError(path, f"{what} lacks <fov_video>, <intrinsic> or <transform>")
        left, top = number(fov, "left", path, what), number(fov, "top", path, what)
        size = (
            int(round(number(fov, "right", path, what) - left + 1)),
            int(round(number(fov, "bottom", path, what) - top + 1)),
        )
        g = {
            k: number(intr, k, path, what)
            for k in ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV")
        }
        skew = number(intr, "skew", path, what, default=0.0)
        K = np.array(
            [
                [g["focalLengthU"] / SUBPIXELS, skew / SUBPIXELS, g["centerPointU"] / SUBPIXELS - left],
                [0.0, g["focalLengthV"] / SUBPIXELS, g["centerPointV"] / SUBPIXELS - top],
                [0.0, 0.0, 1.0],
            ]
        )
        d = [
            number(intr, k, path, what, default=0.0)
            for k in (
                "radialDistortion1",
                "radialDistortion2",
                "tangentalDistortion1",
                "tangentalDistortion2",
                "radialDistortion3",
            )
        ]
        M = np.array([[number(tr, f"r{i}{j}", path, what) for j in (1, 2, 3)] for i in (1, 2, 3)])
        pos = np.array([number(tr, k, path, what) for k in ("x", "y", "z")])
        R = validation.check_rotation(FLIP @ M, path, f"{what} transform")
        out.append(Camera(name, size, K, np.array(d), R, -R @ pos))
    return converted_rig(out, path, "qualisys", "mm")


def write(rig: Rig, path: Path) -> None:
    root = ET.Element("calibration", {"source": "mvbench", "type": "regular"})
    cams = ET.SubElement(root, "cameras")
    for cam in rig.cameras:
        if cam.fisheye or (cam.dist.size > 5 and np.any(cam.dist[5:] != 0)):
            raise InputError(
                path,
                f"camera {cam.name} uses a {'fisheye' if cam.fisheye else 'rational'} lens model, "
                "which a Qualisys calibration cannot hold",
            )
        d = np.zeros(5)
        d[: min(5, cam.dist.size)] = cam.dist[:5]
        w, h = cam.size
        el = ET.SubElement(
            cams,
            "camera",
            {"active": "1", "avg-residual": "0", "model": "none", "serial": cam.name, "viewrotation": "0"},
        )
        for tag in ("fov_marker", "fov_marker_max", "fov_video", "fov_video_max"):
            ET.SubElement(el, tag, {"left": "0", "top": "0", "right": str(w - 1), "bottom": str(h - 1)})
        M = FLIP @ cam.R
        pos = cam.center
        attrs = {f"r{i + 1}{j + 1}": repr(float(M[i, j])) for i in range(3) for j in range(3)}
        attrs.update(x=repr(float(pos[0])), y=repr(float(pos[1])), z=repr(float(pos[2])))
        ET.SubElement(el, "transform", attrs)
        K = cam.K * SUBPIXELS
        ET.SubElement(
            el,
            "intrinsic",
            {
                "focalLengthU": repr(float(K[0, 0])),
                "focalLengthV": repr(float(K[1, 1])),
                "centerPointU": repr(float(K[0, 2])),
                "centerPointV": repr(float(K[1, 2])),
                "skew": repr(float(K[0, 1])),
                "radialDistortion1": repr(float(d[0])),
                "radialDistortion2": repr(float(d[1])),
                "radialDistortion3": repr(float(d[4])),
                "tangentalDistortion1": repr(float(d[2])),
                "tangentalDistortion2": repr(float(d[3])),
                "sensorMinU": "0",
                "sensorMinV": "0",
                "sensorMaxU": repr((w - 1) * SUBPIXELS),
                "sensorMaxV": repr((h - 1) * SUBPIXELS),
            },
        )
    write_xml(root, path)
