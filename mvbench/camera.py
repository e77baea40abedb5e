"""Pinhole cameras with the full OpenCV distortion model, and ordered rigs of them.

Conventions (DESIGN §3): world and camera coordinates in millimetres, camera frame x right,
y down, z forward; ``R``, ``t`` map world → camera (``X_cam = R @ X_world + t``); pixels use
OpenCV's convention (origin at the centre of the top-left pixel). Distortion is
``k1 k2 p1 p2 [k3 [k4 k5 k6]]`` everywhere: projection, undistortion and everything built on them.
A camera may instead be a fisheye (``Camera.fisheye``: OpenCV's ``cv2.fisheye`` equidistant model,
``k1 k2 k3 k4`` on the angle θ from the optical axis).

The projection is written once against an array namespace (``numpy`` or ``jax.numpy``) so the
numpy path used by the metrics and the jax path used by the trainer are the same formula.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

N_DIST = 8  # k1 k2 p1 p2 k3 k4 k5 k6


def pad_dist(dist, xp=np):
    """Pad a distortion vector (4, 5 or 8 terms, leading dims allowed) to the 8-term model."""
    dist = xp.asarray(dist)
    n = dist.shape[-1]
    if n > N_DIST:
        raise ValueError(f"distortion has {n} terms; at most {N_DIST} (k1 k2 p1 p2 k3 k4 k5 k6) are supported")
    if n == N_DIST:
        return dist
    return xp.concatenate([dist, xp.zeros(dist.shape[:-1] + (N_DIST - n,), dtype=dist.dtype)], axis=-1)


def distort_normalized(xy, dist, xp=np):
    """Apply the OpenCV distortion model to normalised image coordinates.

    Args:
        xy: ``[..., 2]`` undistorted normalised coordinates (x/z, y/z).
        dist: ``[8]`` (or broadcastable ``[..., 8]``) k1 k2 p1 p2 k3 k4 k5 k6.
        xp: array namespace (numpy or jax.numpy).

    Returns:
        ``[..., 2]`` distorted normalised coordinates. NaN in → NaN out.
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = (dist[..., i, None] for i in range(N_DIST))
    x = xy[..., 0:1]
    y = xy[..., 1:2]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xp.concatenate([xd, yd], axis=-1)


def project_points(points_world, K, dist, R, t, xp=np):
    """Project world points through one camera, with distortion.

    Args:
        points_world: ``[..., 3]`` world points, mm.
        K: ``[3, 3]`` intrinsics (skew honoured).
        dist: ``[4|5|8]`` OpenCV distortion.
        R: ``[3, 3]`` world → camera rotation.
        t: ``[3]`` world → camera translation, mm.
        xp: array namespace; pass ``jax.numpy`` for a differentiable, jit-able projection.

    Returns:
        ``[..., 2]`` pixel coordinates. NaN points give NaN pixels; points at or behind the
        camera plane are projected by the same formula (callers decide what that means).
    """
    points_cam = xp.einsum("ij,...j->...i", R, points_world) + t
    return project_camera_frame(points_cam, K, dist, xp=xp)


def distort_fisheye(xy, dist, xp=np):
    """OpenCV's fisheye model (``cv2.fisheye``) on normalised coordinates: with ``r = |xy|`` and
    ``θ = atan r``, ``θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`` and the distorted point is
    ``xy · θd / r``.

    Args:
        xy: ``[..., 2]`` undistorted normalised coordinates. dist: ``[4]`` k1 k2 k3 k4.

    Returns:
        ``[..., 2]`` distorted normalised coordinates (NaN in → NaN out).
    """
    k1, k2, k3, k4 = (dist[..., i, None] for i in range(4))
    r = xp.sqrt(xy[..., 0:1] ** 2 + xy[..., 1:2] ** 2)
    small = r < 1e-12
    safe = xp.where(small, 1.0, r)
    th = xp.arctan(safe)
    t2 = th * th
    thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    return xy * xp.where(small, 1.0, thd / safe)


def undistort_fisheye(xyd, dist, n_iter: int = 30):
    """Invert :func:`distort_fisheye` (numpy): Newton on θ from ``θd = |xyd|`` to convergence.

    Returns:
        ``[..., 2]`` undistorted normalised coordinates; NaN stays NaN, and so does a point whose
        θd is beyond the model's monotonic range (no θ in [0, π/2) maps to it).
    """
    k1, k2, k3, k4 = (float(v) for v in np.asarray(dist, np.float64).reshape(-1)[:4])
    xyd = np.asarray(xyd, np.float64)
    thd = np.sqrt(xyd[..., 0] ** 2 + xyd[..., 1] ** 2)
    th = np.minimum(thd, 1.5)
    for _ in range(n_iter):
        t2 = th * th
        f = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - thd
        df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
        step = f / df
        th = th - step
        if np.nanmax(np.abs(step), initial=0.0) < 1e-15:
            break
    t2 = th * th
    bad = (th < 0) | (th >= np.pi / 2) | (np.abs(th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - thd) > 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(thd > 1e-15, np.tan(th) / np.where(thd > 1e-15, thd, 1.0), 1.0)
    scale = np.where(bad | np.isnan(thd), np.nan, scale)
    return xyd * scale[..., None]


def project_camera_frame(points_cam, K, dist, xp=np, fisheye: bool = False):
    """Project camera-frame points ``[..., 3]`` (mm) to pixels ``[..., 2]`` with distortion
    (``fisheye``: ``dist`` is the 4-term ``cv2.fisheye`` model)."""
    xy = points_cam[..., :2] / points_cam[..., 2:3]
    if fisheye:
        xyd = distort_fisheye(xy, xp.asarray(dist), xp=xp)
    else:
        xyd = distort_normalized(xy, pad_dist(dist, xp=xp), xp=xp)
    u = K[0, 0] * xyd[..., 0] + K[0, 1] * xyd[..., 1] + K[0, 2]
    v = K[1, 1] * xyd[..., 1] + K[1, 2]
    return xp.stack([u, v], axis=-1)


def _newton_undistort_step(x, y, x0, y0, d):
    """One Newton step on ``distort(x, y) = (x0, y0)`` with the analytic 2×2 Jacobian (numpy)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    iden = 1.0 / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    rad = num * iden
    drad = (k1 + r2 * (2 * k2 + 3 * k3 * r2) - rad * (k4 + r2 * (2 * k5 + 3 * k6 * r2))) * iden  # d rad / d r²
    fx = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - x0
    fy = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - y0
    a = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    b = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    c = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    with np.errstate(divide="ignore", invalid="ignore"):
        idet = 1.0 / (a * c - b * b)
    sx = (c * fx - b * fy) * idet
    sy = (a * fy - b * fx) * idet
    return x - sx, y - sy, np.maximum(np.abs(sx), np.abs(sy))


def _fixed_point_undistort(x0, y0, d, max_iter, tol):
    """OpenCV's fixed-point undistortion iteration run until the largest update is < ``tol``."""
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    x, y = x0.copy(), y0.copy()
    finite = np.isfinite(x) & np.isfinite(y)
    for _ in range(max_iter):
        r2 = x * x + y * y
        icdist = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
        xn = (x0 - 2 * p1 * x * y - p2 * (r2 + 2 * x * x)) * icdist
        yn = (y0 - p1 * (r2 + 2 * y * y) - 2 * p2 * x * y) * icdist
        step = np.max(np.abs(np.where(finite, xn - x, 0.0)), initial=0.0)
        step = max(step, np.max(np.abs(np.where(finite, yn - y, 0.0)), initial=0.0))
        x, y = xn, yn
        if step < tol:
            break
    return x, y


def undistort_normalized(xyd, dist, max_iter: int = 200, tol: float = 1e-14):
    """Invert :func:`distort_normalized` to convergence (numpy).

    OpenCV's default 5 iterations leave ~0.1 px at k1 ≈ −0.25 near the corners (DESIGN §3). Here:
    two of OpenCV's fixed-point steps, then Newton steps with the analytic 2×2 Jacobian until every
    point's step is < 1e-10 (quadratic convergence: the remaining error is then at rounding level,
    the same root OpenCV's iteration converges to); points where Newton has not converged after 20
    steps (or left the finite range) fall back to the fixed-point iteration run until the largest
    update is below ``tol`` or ``max_iter`` is reached.

    Args:
        xyd: ``[..., 2]`` distorted normalised coordinates.
        dist: distortion, 4, 5 or 8 terms.
        max_iter, tol: of the fixed-point fallback.

    Returns:
        ``[..., 2]`` undistorted normalised coordinates; NaN stays NaN.
    """
    d = pad_dist(np.asarray(dist, dtype=np.float64))
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    xyd = np.asarray(xyd, dtype=np.float64)
    shape = xyd.shape
    x0 = xyd[..., 0].reshape(-1)
    y0 = xyd[..., 1].reshape(-1)
    if not np.any(d):
        return np.stack([x0, y0], axis=-1).reshape(shape)
    x, y = x0, y0
    for _ in range(2):
        r2 = x * x + y * y
        icdist = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
        x, y = ((x0 - 2 * p1 * x * y - p2 * (r2 + 2 * x * x)) * icdist,
                (y0 - p1 * (r2 + 2 * y * y) - 2 * p2 * x * y) * icdist)
    x, y = x.copy(), y.copy()
    live = np.isfinite(x0) & np.isfinite(y0)
    for _ in range(20):
        if not live.any():
            break
        xn, yn, step = _newton_undistort_step(x[live], y[live], x0[live], y0[live], d)
        x[live], y[live] = xn, yn
        live[live] = ~(step < 1e-10)  # NaN steps stay live and end in the fallback
    if live.any():
        x[live], y[live] = _fixed_point_undistort(x0[live], y0[live], d, max_iter, tol)
    return np.stack([x, y], axis=-1).reshape(shape)


@dataclasses.dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera.

    Attributes:
        name: camera name (e.g. ``"cam01"``).
        size: image ``(width, height)`` in px.
        K: ``[3, 3]`` intrinsics.
        dist: distortion, 4, 5 or 8 terms (kept at the length it was given); k1 k2 k3 k4 of
            ``cv2.fisheye`` when ``fisheye``.
        R: ``[3, 3]`` world → camera rotation.
        t: ``[3]`` world → camera translation, mm.
        fisheye: the lens follows OpenCV's fisheye model instead of the pinhole one.
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    fisheye: bool = False

    def __post_init__(self):
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        R = np.asarray(self.R, dtype=np.float64)
        rvec = None
        if R.shape == (3,):
            rvec = R.copy()
            R = rodrigues_to_matrix(R)
        R = R.reshape(3, 3)
        # Keep the Rodrigues vector a camera was built from: matrix → rvec → matrix is not
        # bit-exact, so writing it back (rather than re-deriving it) makes file round trips exact.
        object.__setattr__(self, "_rvec", rvec)
        t = np.asarray(self.t, dtype=np.float64).reshape(3)
        if self.fisheye and dist.size != 4:
            raise ValueError(f"camera {self.name}: a fisheye camera has 4 distortion terms (k1 k2 k3 k4), got {dist.size}")
        if dist.size not in (4, 5, 8):
            raise ValueError(f"camera {self.name}: distortion must have 4, 5 or 8 terms, got {dist.size}")
        object.__setattr__(self, "fisheye", bool(self.fisheye))
        for key, val in (("K", K), ("dist", dist), ("R", R), ("t", t)):
            object.__setattr__(self, key, val)
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues vector of ``R`` (the one the camera was built from, if it was)."""
        if self._rvec is not None:
            return self._rvec.copy()
        return matrix_to_rodrigues(self.R)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, mm."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """``[3, 4]`` projection matrix K [R | t] (no distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def world_to_camera(self, points_world):
        """``[..., 3]`` world mm → camera-frame mm."""
        return np.einsum("ij,...j->...i", self.R, np.asarray(points_world, dtype=np.float64)) + self.t

    def project(self, points_world):
        """``[..., 3]`` world mm → ``[..., 2]`` distorted pixels."""
        if self.fisheye:
            return project_camera_frame(self.world_to_camera(points_world), self.K, self.dist, fisheye=True)
        return project_points(np.asarray(points_world, dtype=np.float64), self.K, self.dist, self.R, self.t)

    def undistort(self, pixels):
        """``[..., 2]`` distorted pixels → ``[..., 2]`` undistorted normalised coordinates (x/z, y/z)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        fx, fy, cx, cy, skew = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2], self.K[0, 1]
        yd = (pixels[..., 1] - cy) / fy
        xd = (pixels[..., 0] - cx - skew * yd) / fx
        if self.fisheye:
            return undistort_fisheye(np.stack([xd, yd], axis=-1), self.dist)
        return undistort_normalized(np.stack([xd, yd], axis=-1), self.dist)

    def undistort_pixels(self, pixels):
        """``[..., 2]`` distorted pixels → the pixels an ideal pinhole camera with the same ``K``
        and no distortion would see (NaN where the undistortion has no answer)."""
        xy = self.undistort(pixels)
        K = self.K
        return np.stack([K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2], K[1, 1] * xy[..., 1] + K[1, 2]], -1)

    def pinhole(self) -> "Camera":
        """The same camera without distortion (what :meth:`undistort_pixels` maps onto)."""
        return self.replace(dist=np.zeros(5), fisheye=False)

    def replace(self, **changes) -> "Camera":
        """A copy with some fields replaced."""
        if "R" not in changes and self._rvec is not None:
            changes["R"] = self._rvec
        return dataclasses.replace(self, **changes)

    def __eq__(self, other):
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            self.name == other.name
            and self.size == other.size
            and self.fisheye == other.fisheye
            and all(np.array_equal(getattr(self, k), getattr(other, k)) for k in ("K", "dist", "R", "t"))
        )


class Rig:
    """An ordered set of cameras (camera order is significant everywhere: index ``c`` of a
    ``[C, ...]`` array is ``rig.cameras[c]``)."""

    def __init__(self, cameras: Sequence[Camera], metadata: dict | None = None):
        self.cameras: list[Camera] = list(cameras)
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate camera names in rig: {names}")
        self.metadata: dict = dict(metadata or {})

    # ---- access -------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self):
        return iter(self.cameras)

    def __getitem__(self, key):
        if isinstance(key, str):
            return self.cameras[self.names.index(key)]
        return self.cameras[key]

    def __eq__(self, other):
        return isinstance(other, Rig) and self.cameras == other.cameras

    def subset(self, names: Sequence[str]) -> "Rig":
        """A rig of the named cameras, in the order given."""
        return Rig([self[n] for n in names], self.metadata)

    # ---- stacked arrays -----------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        return np.stack([c.K for c in self.cameras])

    @property
    def dist(self) -> np.ndarray:
        """``[C, 8]`` distortion padded to the 8-term model.

        Raises:
            InputError: the rig has fisheye cameras, whose 4 terms mean something else; code
                that needs pinhole terms takes :meth:`pinhole` and :meth:`undistort_pixels`.
        """
        fish = [c.name for c in self.cameras if c.fisheye]
        if fish:
            from mvbench.errors import InputError

            raise InputError(None, f"camera(s) {', '.join(fish)} are fisheye: this step needs pinhole distortion "
                                   "terms (undistort the points with Rig.undistort_pixels and use Rig.pinhole)")
        return np.stack([pad_dist(c.dist) for c in self.cameras])

    @property
    def fisheye(self) -> np.ndarray:
        """``[C]`` bool: which cameras use the fisheye model."""
        return np.array([c.fisheye for c in self.cameras], bool)

    def pinhole(self) -> "Rig":
        """The rig with every camera's distortion removed (same K, R, t): together with
        :meth:`undistort_pixels` this lets pinhole-only code (the triangulation kernels) work on
        fisheye rigs — triangulating ``rig.undistort_pixels(px)`` with ``rig.pinhole()`` is
        triangulating ``px`` with ``rig``."""
        return Rig([c.pinhole() for c in self.cameras], self.metadata)

    def undistort_pixels(self, pixels) -> np.ndarray:
        """``[C, ..., 2]`` distorted pixels → ``[C, ..., 2]`` pixels of :meth:`pinhole`'s cameras."""
        px = np.asarray(pixels, dtype=np.float64)
        return np.stack([c.undistort_pixels(px[i]) for i, c in enumerate(self.cameras)])

    @property
    def R(self) -> np.ndarray:
        return np.stack([c.R for c in self.cameras])

    @property
    def t(self) -> np.ndarray:
        return np.stack([c.t for c in self.cameras])

    @property
    def P(self) -> np.ndarray:
        """``[C, 3, 4]`` projection matrices (no distortion)."""
        return np.stack([c.P for c in self.cameras])

    # ---- geometry -----------------------------------------------------------------------
    def project(self, points_world) -> np.ndarray:
        """``[..., 3]`` world mm → ``[C, ..., 2]`` distorted pixels in every camera."""
        pts = np.asarray(points_world, dtype=np.float64)
        return np.stack([c.project(pts) for c in self.cameras])

    def undistort(self, pixels) -> np.ndarray:
        """``[C, ..., 2]`` distorted pixels → ``[C, ..., 2]`` undistorted normalised coordinates."""
        px = np.asarray(pixels, dtype=np.float64)
        return np.stack([c.undistort(px[i]) for i, c in enumerate(self.cameras)])

    def world_to_camera(self, points_world) -> np.ndarray:
        """``[..., 3]`` world → ``[C, ..., 3]`` camera frames, mm."""
        return np.stack([c.world_to_camera(points_world) for c in self.cameras])

    # ---- files --------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path, format: str = "auto") -> "Rig":
        """Read a calibration file (anipose TOML, Pose2Sim TOML or OpenCV ``intri.yml``/``extri.yml``).

        See :mod:`mvbench.calibfiles`. Raises :class:`mvbench.errors.InputError` naming the file.
        """
        from mvbench.calibfiles import read_rig

        return read_rig(path, format=format)

    def save(self, path: str | Path, format: str = "anipose") -> None:
        """Write the rig atomically (``format``: ``anipose`` (default), ``pose2sim`` or ``opencv``)."""
        from mvbench.calibfiles import write_rig

        write_rig(self, path, format=format)


def rodrigues_to_matrix(rvec) -> np.ndarray:
    """``[..., 3]`` Rodrigues vectors → ``[..., 3, 3]`` rotation matrices."""
    r = np.asarray(rvec, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta > 1e-12, r / theta, 0.0)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    Kx = np.stack(
        [np.stack([zero, -kz, ky], -1), np.stack([kz, zero, -kx], -1), np.stack([-ky, kx, zero], -1)], -2
    )
    th = theta[..., None]
    eye = np.broadcast_to(np.eye(3), Kx.shape)
    return eye + np.sin(th) * Kx + (1 - np.cos(th)) * (Kx @ Kx)


def matrix_to_rodrigues(R) -> np.ndarray:
    """``[..., 3, 3]`` rotation matrices → ``[..., 3]`` Rodrigues vectors (via scipy)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))
