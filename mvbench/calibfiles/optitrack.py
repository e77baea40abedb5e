"""OptiTrack Motive's camera calibration export (``.mcal``, XML, usually UTF-16).

Per ``<Calibration><Cameras><Camera Serial=...>`` (named by ``Serial``, in natural order): the image
is ``<Attributes ImagerPixelWidth ImagerPixelHeight>``; the lens is ``<IntrinsicStandardCameraModel>``
(Motive's OpenCV-compatible model; ``<Intrinsic>`` when it is absent): ``HorizontalFocalLength``,
``VerticalFocalLength``, ``LensCenterX/Y`` (px), ``k1 k2 k3`` and ``TangentialX/Y`` (p1, p2);
``<Extrinsic>`` is the camera's position ``X Y Z`` (metres) and ``OrientMatrix0..8``, the camera →
world rotation (row by row) of a camera frame whose y points up and z backwards (OpenGL's), so the
world → camera rotation of OpenCV's frame is ``diag(1, −1, −1) · Mᵀ``. Motive's world is y-up.

Not written (Motive reads its own calibrations only).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mvbench import validation
from mvbench.calibfiles._xml import converted_rig, number
from mvbench.camera import Camera, Rig
from mvbench.errors import InputError

FLIP = np.diag([1.0, -1.0, -1.0])  # OpenGL's camera frame → OpenCV's


def looks_like(root: ET.Element) -> bool:
    return root.find("Calibration/Cameras/Camera") is not None or root.find(".//Camera/Extrinsic") is not None


def read(path: Path, root: ET.Element) -> Rig:
    """The rig of ``path`` from its parsed XML ``root``."""
    cams = root.findall(".//Cameras/Camera")
    if not cams:
        raise InputError(path, "not an OptiTrack calibration (no <Cameras><Camera> elements)")
    out = []
    for i, c in enumerate(cams):
        name = c.get("Serial") or f"camera{i + 1}"
        what = f"camera {name}"
        attrs, ext = c.find("Attributes"), c.find("Extrinsic")
        intr = c.find("IntrinsicStandardCameraModel")
        intr = intr if intr is not None else c.find("Intrinsic")
        if attrs is None or ext is None or intr is None:
            raise InputError(path, f"{what} lacks <Attributes>, <Extrinsic> or an intrinsic model")
        size = (
            int(number(attrs, "ImagerPixelWidth", path, what)),
            int(number(attrs, "ImagerPixelHeight", path, what)),
        )
        K = np.array(
            [
                [
                    number(intr, "HorizontalFocalLength", path, what),
                    0.0,
                    number(intr, "LensCenterX", path, what),
                ],
                [
                    0.0,
                    number(intr, "VerticalFocalLength", path, what),
                    number(intr, "LensCenterY", path, what),
                ],
                [0.0, 0.0, 1.0],
            ]
        )
        d = np.array(
            [
                number(intr, k, path, what, default=0.0)
                for k in ("k1", "k2", "TangentialX", "TangentialY", "k3")
            ]
        )
        M = np.array([number(ext, f"OrientMatrix{k}", path, what) for k in range(9)]).reshape(3, 3)
        pos_mm = 1000.0 * np.array([number(ext, k, path, what) for k in ("X", "Y", "Z")])
        R = validation.check_rotation(FLIP @ M.T, path, f"{what} OrientMatrix")
        out.append(Camera(name, size, K, d, R, -R @ pos_mm))
    return converted_rig(out, path, "optitrack", "m")


def write(rig: Rig, path: Path) -> None:
    raise InputError(
        path,
        "OptiTrack .mcal files are not written (Motive reads its own calibrations only); "
        "write anipose, pose2sim, qualisys, caliscope or opencv",
    )
