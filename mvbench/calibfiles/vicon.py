"""Vicon's calibration file (``.xcp``, XML), read as Pose2Sim converts it.

Per ``<Camera>`` (the video cameras — ``ISDV="1"`` or a ``TYPE`` naming video — when the file has
any, else every camera; named by ``DEVICEID``, in natural order): ``SENSOR_SIZE`` is the image
(width, height, px); from its first ``<KeyFrames><KeyFrame>``: ``FOCAL_LENGTH`` (px; fy =
FOCAL_LENGTH / ``PIXEL_ASPECT_RATIO``), ``PRINCIPAL_POINT`` (px), ``POSITION`` (the camera centre,
mm) and ``ORIENTATION``, the world → camera rotation as a quaternion ``x y z w``. Lens:
``VICON_RADIAL2 = "<model> <cx> <cy> <w1> <w2> ..."`` (or ``VICON_RADIAL = "<w1> <w2>"``) gives
k1 = w1, k2 = w2 of the OpenCV model, as Pose2Sim takes them; Vicon applies its terms about its own
distortion centre, so on a strongly distorted lens check the result against a board calibration
(``mvbench calibration compare``).

Not written: Vicon's lens model is not OpenCV's.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mvbench.calibfiles._xml import converted_rig, number, numbers
from mvbench.camera import Camera, Rig
from mvbench.errors import InputError


def looks_like(root: ET.Element) -> bool:
    return root.find("Camera") is not None and root.find("Camera").get("DEVICEID") is not None


def _is_video(el: ET.Element) -> bool:
    return el.get("ISDV") == "1" or "video" in el.get("TYPE", "").lower()


def read(path: Path, root: ET.Element) -> Rig:
    """The rig of ``path`` from its parsed XML ``root``."""
    from scipy.spatial.transform import Rotation

    if not looks_like(root):
        raise InputError(path, "not a Vicon calibration (no <Camera DEVICEID=...> elements)")
    every = root.findall("Camera")
    cams = [c for c in every if _is_video(c)] or every
    out = []
    for c in cams:
        name = c.get("DEVICEID")
        what = f"camera {name}"
        kf = c.find("KeyFrames/KeyFrame")
        if kf is None:
            raise InputError(path, f"{what} has no <KeyFrames><KeyFrame>")
        w, h = numbers(c, "SENSOR_SIZE", path, 2, what)
        f = number(kf, "FOCAL_LENGTH", path, what)
        aspect = number(c, "PIXEL_ASPECT_RATIO", path, what, default=1.0)
        cx, cy = numbers(kf, "PRINCIPAL_POINT", path, 2, what)
        skew = number(c, "SKEW", path, what, default=0.0)
        K = np.array([[f, skew, cx], [0.0, f / aspect, cy], [0.0, 0.0, 1.0]])
        if kf.get("VICON_RADIAL2") is not None:
            terms = kf.get("VICON_RADIAL2").split()[3:5]
        else:
            terms = (kf.get("VICON_RADIAL") or "0 0").split()[:2]
        try:
            k1, k2 = (float(v) for v in terms)
        except ValueError:
            raise InputError(
                path,
                f"{what}: VICON_RADIAL2 must read '<model> <cx> <cy> <w1> <w2> ...', "
                f"got {kf.get('VICON_RADIAL2')!r}",
            ) from None
        q = numbers(kf, "ORIENTATION", path, 4, what)
        if not np.isclose(np.linalg.norm(q), 1.0, atol=1e-3):
            raise InputError(path, f"{what}: ORIENTATION {q.tolist()} is not a unit quaternion")
        R = Rotation.from_quat(q).as_matrix()  # x y z w, world → camera
        pos = numbers(kf, "POSITION", path, 3, what)
        out.append(
            Camera(name, (int(round(w)), int(round(h))), K, np.array([k1, k2, 0.0, 0.0, 0.0]), R, -R @ pos)
        )
    return converted_rig(out, path, "vicon", "mm")


def write(rig: Rig, path: Path) -> None:
    raise InputError(
        path,
        "Vicon .xcp files are not written (Vicon's lens model is not OpenCV's); "
        "write anipose, pose2sim, qualisys, caliscope or opencv",
    )
