"""Checks of calibration files: image size, intrinsics, rotation, distortion, rig scale."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from jaxtyping import Float

from mvbench.errors import InputError
from mvbench.validation._keypoints import check_name
from mvbench.validation._types import Where

if TYPE_CHECKING:
    from mvbench.camera import Camera, Rig


def _numbers(value: object, shape: tuple[int, ...], field: str, where: Where) -> np.ndarray:
    if isinstance(value, str) or isinstance(value, bool):
        raise InputError(where, f"{field} must be numbers of shape {shape}, got {value!r}")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(where, f"{field} must be numbers of shape {shape}, got {value!r}") from None
    if shape and a.shape != shape:
        raise InputError(where, f"{field} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(where, f"{field} holds NaN or infinite values: {a.tolist()}")
    return a


def check_image_size(value: object, where: Where, field: str = "size") -> tuple[int, int]:
    """``[width, height]`` as two positive whole numbers (``"1920x1080"`` is refused, not parsed)."""
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or any(isinstance(v, (bool, str)) or not isinstance(v, (int, float)) for v in value)
    ):
        raise InputError(where, f"{field} must be [width, height] in px, e.g. [1920, 1080]; got {value!r}")
    if any(not math.isfinite(v) or v <= 0 or v != int(v) for v in value):
        raise InputError(where, f"{field} must be two positive whole numbers of px, got {list(value)}")
    return int(value[0]), int(value[1])


def check_intrinsics(K: object, where: Where, field: str = "matrix") -> Float[np.ndarray, "3 3"]:
    """A 3×3 pinhole matrix: finite, fx and fy > 0, last row [0, 0, 1]."""
    K = _numbers(K, (3, 3), field, where)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(
            where, f"{field} focal lengths must be > 0 px, got fx = {K[0, 0]:g}, fy = {K[1, 1]:g}"
        )
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise InputError(where, f"{field} must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    return K


def check_rotation(
    R: object, where: Where, field: str = "rotation", tol: float = 1e-4
) -> Float[np.ndarray, "3 3"]:
    """A Rodrigues vector (3) or a proper rotation matrix (3×3: orthonormal, determinant +1; ``tol``
    allows matrices written with 6 decimals)."""
    a = _numbers(R, (), field, where)
    if a.shape == (3,):
        return a
    if a.shape != (3, 3):
        raise InputError(
            where, f"{field} must be a Rodrigues vector [rx, ry, rz] or a 3×3 matrix, got shape {a.shape}"
        )
    err = float(np.abs(a.T @ a - np.eye(3)).max())
    if err > tol or np.linalg.det(a) < 0:
        raise InputError(
            where,
            f"{field} is not a rotation matrix (|RᵀR − I| = {err:.2g}, det = "
            f"{np.linalg.det(a):.4g}); re-export it, or give the Rodrigues vector",
        )
    return a


def check_distortion(dist: object, where: Where, field: str = "distortions") -> Float[np.ndarray, " n"]:
    a = _numbers(dist, (), field, where).reshape(-1)
    if a.size not in (4, 5, 8):
        raise InputError(
            where, f"{field} must have 4, 5 or 8 terms (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {a.size}"
        )
    return a


# Camera centres of a real rig lie between a few cm and some tens of metres apart.
RIG_SPREAD_MM = (20.0, 100_000.0)


def _spread(centres: Float[np.ndarray, "cams 3"]) -> float:
    """The largest distance between camera centres (one camera: its distance from the origin)."""
    if len(centres) > 1:
        return float(np.max(np.linalg.norm(centres[:, None] - centres[None], axis=-1)))
    return float(np.linalg.norm(centres[0]))


def infer_translation_units(centres: Float[np.ndarray, "cams 3"], where: Where) -> str:
    """The units of a calibration that states none (aniposelib writes no ``units`` line): "mm" or
    "m", whichever alone puts the camera centres a plausible distance apart
    (:data:`RIG_SPREAD_MM`). A rig plausible both ways (or neither) is refused with the fix; the
    choice is reported on stderr so the user can make it explicit.
    """
    import sys

    spread = _spread(centres)
    if spread == 0.0:  # an intrinsics-only rig: no translations for the units to scale
        return "mm"
    lo, hi = RIG_SPREAD_MM
    fits = [u for u, scale in (("mm", 1.0), ("m", 1000.0)) if lo <= spread * scale <= hi]
    if len(fits) != 1:
        raise InputError(
            where,
            "[metadata] has no 'units' and the translations fit "
            f'{"both mm and m" if fits else "neither mm nor m"}: add units = "mm" (or "m")',
        )
    print(
        f"mvbench: warning: {where}: [metadata] has no 'units'; translations read as {fits[0]} "
        f"(cameras {spread * (1.0 if fits[0] == 'mm' else 1000.0) / 1000:.2f} m apart): add "
        f'units = "{fits[0]}" to say so',
        file=sys.stderr,
    )
    return fits[0]


def check_rig_scale(rig: Rig, units: str, where: Where) -> None:
    """Plausibility of the translations' units: the largest distance between camera centres (or of
    a single camera from the origin), in mm, must lie within :data:`RIG_SPREAD_MM`. A rig given in
    metres but labelled mm has its cameras a few mm apart; mm labelled metres, kilometres."""
    spread = _spread(np.stack([c.center for c in rig.cameras]))
    if spread == 0.0:  # an intrinsics-only rig: no extrinsics to judge
        return
    lo, hi = RIG_SPREAD_MM
    if spread < lo:
        raise InputError(
            where,
            f"[metadata] units = {units!r} puts the cameras only {spread:.3g} mm apart; the "
            f'translations look like metres: set units = "m"',
        )
    if spread > hi:
        raise InputError(
            where,
            f"[metadata] units = {units!r} puts the cameras {spread / 1e6:.3g} km apart; the "
            f'translations look like millimetres: set units = "mm"',
        )


def check_camera_section(name: str, sec: Mapping[str, Any], path: Where) -> dict[str, Any]:
    """One camera section of a TOML calibration (anipose or Pose2Sim): field by field.

    Returns:
        ``dict(name, size, K, dist, R, t, fisheye)`` with arrays (translation in the file's units).
    """
    where = path
    missing = [k for k in ("matrix", "distortions", "rotation", "translation") if k not in sec]
    if missing:
        raise InputError(where, f"section [{name}] lacks {', '.join(missing)}")
    fisheye = sec.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise InputError(where, f"section [{name}] fisheye must be true or false, got {fisheye!r}")
    if fisheye and len(np.asarray(sec["distortions"]).reshape(-1)) != 4:
        raise InputError(
            where, f"section [{name}] is a fisheye camera: distortions must be its 4 terms (k1 k2 k3 k4)"
        )
    cam_name = check_name("camera", str(sec.get("name", name)), where)
    size = check_image_size(sec["size"], where, f"[{name}] size") if "size" in sec else (0, 0)
    return dict(
        name=cam_name,
        size=size,
        K=check_intrinsics(sec["matrix"], where, f"[{name}] matrix"),
        dist=check_distortion(sec["distortions"], where, f"[{name}] distortions"),
        R=check_rotation(sec["rotation"], where, f"[{name}] rotation"),
        t=_numbers(sec["translation"], (3,), f"[{name}] translation", where),
        fisheye=fisheye,
    )


def check_camera(cam: Camera, where: Where) -> None:
    """The same checks on a built :class:`~mvbench.camera.Camera` (formats without TOML sections)."""
    check_name("camera", cam.name, where)
    if cam.size != (0, 0):
        check_image_size(list(cam.size), where, f"camera {cam.name} size")
    check_intrinsics(cam.K, where, f"camera {cam.name} K")
    check_distortion(cam.dist, where, f"camera {cam.name} dist")
    check_rotation(cam.R, where, f"camera {cam.name} R")
    _numbers(cam.t, (3,), f"camera {cam.name} T", where)


#: Camera centres closer than this (mm) give no baseline to triangulate from.
COINCIDENT_MM = 1.0


def check_rig_triangulable(rig: Rig, where: Where) -> None:
    """A rig of two or more cameras must have a baseline: no two camera centres may coincide
    (within :data:`COINCIDENT_MM`). Every ray of two coincident cameras passes through the same
    point, so no 3D point can be triangulated from them: an intrinsics-only calibration (every
    camera at the origin) or the same footage calibrated as two cameras. A single camera passes.

    Raises:
        InputError: naming the cameras that coincide and what to do.
    """
    if len(rig.cameras) < 2:
        return
    centres = np.stack([c.center for c in rig.cameras])
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    i, j = np.triu_indices(len(centres), 1)
    close = d[i, j] < COINCIDENT_MM
    if not close.any():
        return
    names = rig.names
    if close.all() and np.abs(centres).max() < COINCIDENT_MM:
        raise InputError(
            where,
            f"every camera ({', '.join(names)}) sits at the origin: an intrinsics-only "
            "calibration cannot triangulate; calibrate the extrinsics too (mvbench calibrate "
            "without --intrinsics-only) or give the rig's full calibration",
        )
    pairs = [(names[a], names[b], d[a, b]) for a, b in zip(i[close], j[close])]
    a, b, dist = pairs[0]
    more = f" (and {len(pairs) - 1} more pair(s))" if len(pairs) > 1 else ""
    raise InputError(
        where,
        f"cameras {a} and {b} coincide (centres {dist:.2f} mm apart){more}: no 3D point can be "
        "triangulated from them; was the same footage given for both? Recalibrate with each "
        "camera's own video",
    )
