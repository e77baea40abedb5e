"""Synthetic camera rigs: cameras on tripods around and above a mat (world z up, mat plane z = 0).

Every camera looks at (near) the mat centre from 1.2–2 m, with realistic 1080p intrinsics and
OpenCV distortion (k1 k2 p1 p2 k3). A cohort has one nominal rig; each session gets a small
jitter of it (tripods are moved a little between sessions). Training sessions use a single
camera whose pose is drawn afresh per infant.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from mvbench.camera import Camera, Rig
from mvbench.rotations import matrix_to_rotvec, rotvec_to_matrix


def look_at(
    center: Float[np.ndarray, " 3"],
    target: Float[np.ndarray, " 3"],
    roll: float = 0.0,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> tuple[Float[np.ndarray, "3 3"], Float[np.ndarray, " 3"]]:
    """World → camera ``R [3, 3]``, ``t [3]`` (mm) for a camera at ``center`` looking at ``target``.

    The camera's z axis points at the target; its image "up" (−y) is as close to world ``up`` as
    possible, then rotated by ``roll`` radians about the optical axis.
    """
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:  # looking straight down: any horizontal x will do
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    if roll:
        R = rotvec_to_matrix(np.array([0.0, 0.0, roll])) @ R
    return R, -R @ center


def random_intrinsics(
    rng: np.random.Generator,
    image_size: tuple[int, int] = (1920, 1080),
) -> tuple[Float[np.ndarray, "3 3"], Float[np.ndarray, " 5"]]:
    """``K [3, 3]`` (fx≈fy in 1100–1600 px, principal point near the centre, no skew) and a
    5-term distortion (k1 −0.3…−0.1 and k2, k3 chosen so the lens stays monotonic over the image)."""
    w, h = image_size
    s = max(w, h) / 1920.0
    fx = rng.uniform(1100, 1600) * s
    fy = fx * (1 + rng.uniform(-0.004, 0.004))
    cx = (w - 1) / 2 + rng.uniform(-0.01, 0.01) * w
    cy = (h - 1) / 2 + rng.uniform(-0.01, 0.01) * h
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    k1 = rng.uniform(-0.3, -0.1)
    k2 = rng.uniform(0.05, 0.15)
    p1, p2 = rng.uniform(-1e-3, 1e-3, size=2)
    k3 = rng.uniform(-0.02, 0.02)
    return K, np.array([k1, k2, p1, p2, k3])


def camera_on_tripod(
    rng: np.random.Generator, name: str, azimuth: float, image_size: tuple[int, int] = (1920, 1080)
) -> Camera:
    """One camera at ``azimuth`` (rad, about world z), 1.2–2 m from the mat centre, 35–65° above
    the mat plane, looking at a point within ~5 cm of the centre."""
    dist = rng.uniform(1200.0, 2000.0)
    elev = np.deg2rad(rng.uniform(35.0, 65.0))
    center = dist * np.array([np.cos(elev) * np.cos(azimuth), np.cos(elev) * np.sin(azimuth), np.sin(elev)])
    target = np.array([*rng.uniform(-50.0, 50.0, size=2), 0.0])
    R, t = look_at(center, target, roll=rng.uniform(-0.05, 0.05))
    K, dist_coef = random_intrinsics(rng, image_size)
    # built from the Rodrigues vector, as a calibration file stores it, so files round-trip exactly
    return Camera(name, tuple(image_size), K, dist_coef, matrix_to_rotvec(R), t)


def camera_names(n: int) -> list[str]:
    """``cam01`` … ``camNN``."""
    return [f"cam{i + 1:02d}" for i in range(n)]


def nominal_rig(
    rng: np.random.Generator, n_cameras: int = 8, image_size: tuple[int, int] = (1920, 1080)
) -> Rig:
    """``n_cameras`` tripods spread evenly around the mat (±10° azimuth jitter)."""
    az0 = rng.uniform(0, 2 * np.pi)
    cams = []
    for i, name in enumerate(camera_names(n_cameras)):
        az = az0 + 2 * np.pi * i / n_cameras + np.deg2rad(rng.uniform(-10, 10))
        cams.append(camera_on_tripod(rng, name, az, image_size))
    return Rig(cams, metadata={"units": "mm", "error": 0.0})


def ring_rig(
    n_cameras: int,
    seed: int = 0,
    dist: tuple[float, ...] = (-0.25, 0.08, 0.001, -0.001, -0.01),
    radius: float = 3000.0,
    elevation: tuple[float, float] = (0.35, 0.9),
    fy_ratio: float = 1.0,
    image_size: tuple[int, int] = (1920, 1080),
) -> Rig:
    """A test/benchmark rig: ``n_cameras`` on a ring of ``radius`` mm around the origin (±0.2 rad
    azimuth jitter, ``elevation`` rad range), looking at a point ~N(0, 50 mm) from it; focal
    1300–1500 px (fy = fx·``fy_ratio``), principal point within ±20 px of the image centre and
    ``dist`` scaled by U(0.8, 1.2) per term. Deterministic per ``seed``."""
    rng = np.random.default_rng(seed)
    w, h = image_size
    cams = []
    for c, name in enumerate(camera_names(n_cameras)):
        az = 2 * np.pi * c / n_cameras + rng.uniform(-0.2, 0.2)
        el = rng.uniform(*elevation)
        center = radius * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        R, t = look_at(center, rng.normal(0, 50, 3))
        f = rng.uniform(1300, 1500)
        K = [[f, 0, w / 2 + rng.uniform(-20, 20)], [0, f * fy_ratio, h / 2 + rng.uniform(-20, 20)], [0, 0, 1]]
        cams.append(
            Camera(name, tuple(image_size), K, np.array(dist) * rng.uniform(0.8, 1.2, len(dist)), R, t)
        )
    return Rig(cams)


def jitter_rig(
    rig: Rig, rng: np.random.Generator, rot_deg: float = 0.5, trans_mm: float = 10.0, focal_rel: float = 0.005
) -> Rig:
    """The same rig after the tripods were set up again: each camera rotated by ≲ ``rot_deg``,
    moved by ≲ ``trans_mm`` and refocused by ≲ ``focal_rel`` (relative); distortion unchanged."""
    cams = []
    for cam in rig.cameras:
        dR = rotvec_to_matrix(rng.normal(0, np.deg2rad(rot_deg) / np.sqrt(3), size=3))
        center = cam.center + rng.normal(0, trans_mm / np.sqrt(3), size=3)
        rvec = matrix_to_rotvec(dR @ cam.R)
        R = rotvec_to_matrix(rvec)
        K = cam.K.copy()
        f = 1 + rng.uniform(-focal_rel, focal_rel)
        K[0, 0] *= f
        K[1, 1] *= f
        cams.append(cam.replace(K=K, R=rvec, t=-R @ center))
    return Rig(cams, metadata=dict(rig.metadata))


def single_camera_rig(
    rng: np.random.Generator, name: str = "cam01", image_size: tuple[int, int] = (1920, 1080)
) -> Rig:
    """A one-camera rig at a random azimuth (a training infant's home recording)."""
    return Rig(
        [camera_on_tripod(rng, name, rng.uniform(0, 2 * np.pi), image_size)],
        metadata={"units": "mm", "error": 0.0},
    )
