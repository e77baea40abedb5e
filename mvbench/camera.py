"""Pinhole cameras with the full OpenCV distortion model, and ordered rigs of them.

Conventions (``docs/formats.md``): world and camera coordinates in millimetres, camera frame x right,
y down, z forward; ``R``, ``t`` map world → camera (``X_cam = R @ X_world + t``); pixels use
OpenCV's convention (origin at the centre of the top-left pixel). Distortion is
``k1 k2 p1 p2 [k3 [k4 k5 k6]]`` everywhere: projection, undistortion and everything built on them.
A camera may instead be a fisheye (``Camera.fisheye``: OpenCV's ``cv2.fisheye`` equidistant model,
``k1 k2 k3 k4`` on the angle θ from the optical axis).

The lens model (projection, undistortion) is :mod:`mvbench.lens`, its one definition, shared by
the numpy, JAX and numba paths. Calibration files are read and written by :mod:`mvbench.calibfiles`
(:func:`~mvbench.calibfiles.read_rig`, :func:`~mvbench.calibfiles.write_rig`); this module holds
the data only.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Iterator, Sequence

import numpy as np
from jaxtyping import Bool, Float

# The lens model lives in mvbench.lens (its one definition); these names stay importable from here.
from mvbench.lens import (  # noqa: E402, F401
    N_DIST,
    distort_fisheye,
    distort_normalized,
    from_pixels,
    pad_dist,
    project_camera_frame,
    project_points,
    undistort_fisheye,
    undistort_normalized,
)

# Rotation vectors are mvbench.rotations' (their one definition); the OpenCV names stay importable.
from mvbench.rotations import matrix_to_rotvec as matrix_to_rodrigues  # noqa: E402
from mvbench.rotations import rotvec_to_matrix as rodrigues_to_matrix  # noqa: E402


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
    K: Float[np.ndarray, "3 3"]
    dist: Float[np.ndarray, " n_dist"]
    R: Float[np.ndarray, "3 3"]  # a Rodrigues vector [3] is accepted and converted
    t: Float[np.ndarray, "3"]
    fisheye: bool = False

    def __post_init__(self) -> None:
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
            raise ValueError(
                f"camera {self.name}: a fisheye camera has 4 distortion terms (k1 k2 k3 k4), got {dist.size}"
            )
        if dist.size not in (4, 5, 8):
            raise ValueError(f"camera {self.name}: distortion must have 4, 5 or 8 terms, got {dist.size}")
        object.__setattr__(self, "fisheye", bool(self.fisheye))
        for key, val in (("K", K), ("dist", dist), ("R", R), ("t", t)):
            object.__setattr__(self, key, val)
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    @property
    def rvec(self) -> Float[np.ndarray, "3"]:
        """Rodrigues vector of ``R`` (the one the camera was built from, if it was)."""
        if self._rvec is not None:
            return self._rvec.copy()
        return matrix_to_rodrigues(self.R)

    @property
    def center(self) -> Float[np.ndarray, "3"]:
        """Camera centre in world coordinates, mm."""
        return -self.R.T @ self.t

    @property
    def P(self) -> Float[np.ndarray, "3 4"]:
        """``[3, 4]`` projection matrix K [R | t] (no distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def world_to_camera(self, points_world: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch 3"]:
        """``[..., 3]`` world mm → camera-frame mm."""
        return np.einsum("ij,...j->...i", self.R, np.asarray(points_world, dtype=np.float64)) + self.t

    def project(self, points_world: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch 2"]:
        """``[..., 3]`` world mm → ``[..., 2]`` distorted pixels."""
        if self.fisheye:
            return project_camera_frame(self.world_to_camera(points_world), self.K, self.dist, fisheye=True)
        return project_points(np.asarray(points_world, dtype=np.float64), self.K, self.dist, self.R, self.t)

    def undistort(self, pixels: Float[np.ndarray, "*batch 2"]) -> Float[np.ndarray, "*batch 2"]:
        """``[..., 2]`` distorted pixels → ``[..., 2]`` undistorted normalised coordinates (x/z, y/z)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        K = self.K
        xd, yd = from_pixels(pixels[..., 0], pixels[..., 1], K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
        if self.fisheye:
            return undistort_fisheye(np.stack([xd, yd], axis=-1), self.dist)
        return undistort_normalized(np.stack([xd, yd], axis=-1), self.dist)

    def undistort_pixels(self, pixels: Float[np.ndarray, "*batch 2"]) -> Float[np.ndarray, "*batch 2"]:
        """``[..., 2]`` distorted pixels → the pixels an ideal pinhole camera with the same ``K``
        and no distortion would see (NaN where the undistortion has no answer)."""
        xy = self.undistort(pixels)
        K = self.K
        return np.stack(
            [K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2], K[1, 1] * xy[..., 1] + K[1, 2]], -1
        )

    def pinhole(self) -> "Camera":
        """The same camera without distortion (what :meth:`undistort_pixels` maps onto)."""
        return self.replace(dist=np.zeros(5), fisheye=False)

    def replace(self, **changes: Any) -> "Camera":
        """A copy with some fields replaced."""
        if "R" not in changes and self._rvec is not None:
            changes["R"] = self._rvec
        return dataclasses.replace(self, **changes)

    def __eq__(self, other: object) -> bool:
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

    def __init__(self, cameras: Sequence[Camera], metadata: dict | None = None) -> None:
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

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            return self.cameras[self.names.index(key)]
        return self.cameras[key]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Rig) and self.cameras == other.cameras

    def subset(self, names: Sequence[str]) -> "Rig":
        """A rig of the named cameras, in the order given."""
        return Rig([self[n] for n in names], self.metadata)

    # ---- stacked arrays -----------------------------------------------------------------
    @property
    def K(self) -> Float[np.ndarray, "cams 3 3"]:
        return np.stack([c.K for c in self.cameras])

    @property
    def dist(self) -> Float[np.ndarray, "cams 8"]:
        """``[C, 8]`` distortion padded to the 8-term model.

        Raises:
            InputError: the rig has fisheye cameras, whose 4 terms mean something else; code
                that needs pinhole terms takes :meth:`pinhole` and :meth:`undistort_pixels`.
        """
        fish = [c.name for c in self.cameras if c.fisheye]
        if fish:
            from mvbench.errors import InputError

            raise InputError(
                None,
                f"camera(s) {', '.join(fish)} are fisheye: this step needs pinhole distortion "
                "terms (undistort the points with Rig.undistort_pixels and use Rig.pinhole)",
            )
        return np.stack([pad_dist(c.dist) for c in self.cameras])

    @property
    def fisheye(self) -> Bool[np.ndarray, " cams"]:
        """``[C]`` bool: which cameras use the fisheye model."""
        return np.array([c.fisheye for c in self.cameras], bool)

    def pinhole(self) -> "Rig":
        """The rig with every camera's distortion removed (same K, R, t): together with
        :meth:`undistort_pixels` this lets pinhole-only code (the triangulation kernels) work on
        fisheye rigs — triangulating ``rig.undistort_pixels(px)`` with ``rig.pinhole()`` is
        triangulating ``px`` with ``rig``."""
        return Rig([c.pinhole() for c in self.cameras], self.metadata)

    def undistort_pixels(
        self, pixels: Float[np.ndarray, "cams *batch 2"]
    ) -> Float[np.ndarray, "cams *batch 2"]:
        """``[C, ..., 2]`` distorted pixels → ``[C, ..., 2]`` pixels of :meth:`pinhole`'s cameras."""
        px = np.asarray(pixels, dtype=np.float64)
        return np.stack([c.undistort_pixels(px[i]) for i, c in enumerate(self.cameras)])

    @property
    def R(self) -> Float[np.ndarray, "cams 3 3"]:
        return np.stack([c.R for c in self.cameras])

    @property
    def t(self) -> Float[np.ndarray, "cams 3"]:
        return np.stack([c.t for c in self.cameras])

    @property
    def P(self) -> Float[np.ndarray, "cams 3 4"]:
        """``[C, 3, 4]`` projection matrices (no distortion)."""
        return np.stack([c.P for c in self.cameras])

    # ---- geometry -----------------------------------------------------------------------
    def project(self, points_world: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "cams *batch 2"]:
        """``[..., 3]`` world mm → ``[C, ..., 2]`` distorted pixels in every camera."""
        pts = np.asarray(points_world, dtype=np.float64)
        return np.stack([c.project(pts) for c in self.cameras])

    def undistort(self, pixels: Float[np.ndarray, "cams *batch 2"]) -> Float[np.ndarray, "cams *batch 2"]:
        """``[C, ..., 2]`` distorted pixels → ``[C, ..., 2]`` undistorted normalised coordinates."""
        px = np.asarray(pixels, dtype=np.float64)
        return np.stack([c.undistort(px[i]) for i, c in enumerate(self.cameras)])

    def world_to_camera(
        self, points_world: Float[np.ndarray, "*batch 3"]
    ) -> Float[np.ndarray, "cams *batch 3"]:
        """``[..., 3]`` world → ``[C, ..., 3]`` camera frames, mm."""
        return np.stack([c.world_to_camera(points_world) for c in self.cameras])
