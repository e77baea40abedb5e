"""OpenCV YAML as EasyMocap writes it: ``intri.yml`` (``names``, ``K_x``, ``dist_x``) and
``extri.yml`` (``R_x`` Rodrigues, ``Rot_x``, ``T_x`` in metres). ``path`` is the folder holding
both files or either file. Image sizes are stored as ``W_x``/``H_x`` (read when present)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvbench import _atomic, validation
from mvbench.camera import Camera, Rig
from mvbench.errors import InputError


def _pair(path: Path) -> tuple[Path, Path]:
    folder = path if path.is_dir() else path.parent
    return folder / "intri.yml", folder / "extri.yml"


def _read_names(fs) -> list[str]:
    node = fs.getNode("names")
    return [node.at(i).string() for i in range(node.size())]


def read(path: Path, document: None = None) -> Rig:
    """The rig of the pair at ``path`` (OpenCV reads the YAML itself: ``document`` is unused)."""
    import cv2  # imported here: `import mvbench` and `mvbench --help` should not load OpenCV

    intri, extri = _pair(path)
    for p in (intri, extri):
        if not p.exists():
            raise InputError(p, "OpenCV calibration needs both intri.yml and extri.yml")
    fi = cv2.FileStorage(str(intri), cv2.FILE_STORAGE_READ)
    fe = cv2.FileStorage(str(extri), cv2.FILE_STORAGE_READ)
    names = _read_names(fi)
    if not names:
        raise InputError(intri, "no 'names' list")
    cams = []
    for n in names:
        K = fi.getNode(f"K_{n}").mat()
        dist = fi.getNode(f"dist_{n}").mat()
        rot = fe.getNode(f"Rot_{n}").mat()
        if rot is None:
            rot = cv2.Rodrigues(fe.getNode(f"R_{n}").mat())[0]
        T = fe.getNode(f"T_{n}").mat()
        if K is None or dist is None or T is None:
            raise InputError(intri, f"camera {n} lacks K, dist or T")
        w = fi.getNode(f"W_{n}")
        h = fi.getNode(f"H_{n}")
        size = (int(w.real()), int(h.real())) if not w.empty() and not h.empty() else (0, 0)
        cams.append(Camera(n, size, K, np.asarray(dist).reshape(-1), rot, np.asarray(T).reshape(3) * 1000.0))
    fi.release()
    fe.release()
    for cam in cams:
        validation.check_camera(cam, intri)
    rig = Rig(cams, metadata={"units": "mm"})
    validation.check_rig_scale(rig, "m", extri)  # EasyMocap's T_x are metres
    return rig


def write(rig: Rig, path: Path) -> None:
    import cv2

    # a path without a suffix is the folder to write into (it may not exist yet)
    fish = [c.name for c in rig.cameras if c.fisheye]
    if fish:
        raise InputError(
            path,
            f"camera(s) {', '.join(fish)} are fisheye: intri.yml has no field to say so; use the anipose TOML",
        )
    folder = path if path.suffix == "" else path.parent
    folder.mkdir(parents=True, exist_ok=True)
    intri, extri = folder / "intri.yml", folder / "extri.yml"
    # OpenCV picks the format from the name
    with _atomic.atomic_path(intri, suffix=".yml") as ti, _atomic.atomic_path(extri, suffix=".yml") as te:
        fi = cv2.FileStorage(str(ti), cv2.FILE_STORAGE_WRITE)
        fe = cv2.FileStorage(str(te), cv2.FILE_STORAGE_WRITE)
        fi.write("names", rig.names)
        fe.write("names", rig.names)
        for cam in rig.cameras:
            fi.write(f"K_{cam.name}", cam.K)
            fi.write(f"dist_{cam.name}", cam.dist.reshape(1, -1))
            fi.write(f"W_{cam.name}", int(cam.size[0]))
            fi.write(f"H_{cam.name}", int(cam.size[1]))
            fe.write(f"R_{cam.name}", cam.rvec.reshape(3, 1))
            fe.write(f"Rot_{cam.name}", cam.R)
            fe.write(f"T_{cam.name}", (cam.t / 1000.0).reshape(3, 1))
        fi.release()
        fe.release()
