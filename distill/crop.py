"""Top-down crop camera: a padded, fixed-aspect box of the full image resampled to a fixed size.

The crop is a pure change of intrinsics (no rotation): the camera frame is the full camera's.
Pixel convention (docs/formats.md, "Units and conventions"): origin at the top-left pixel's centre, so pixel ``i`` covers
``[i − ½, i + ½]``. A crop box ``(x0, y0, w, h)`` is given in those continuous full-image
coordinates; ``x0`` is the box's left edge; crop pixel ``j`` has its centre at ``x0 + (j + ½)·w/W``.
Distortion: the crops are of the **distorted** frame (what a teacher sees), and training projects
through the full lens model: :meth:`CropCamera.project` with ``dist`` and the renderer's
``lens = (K_full, dist)`` (:mod:`distill.render`) both run :func:`project_to_crop`, the lens model
of :mod:`mvbench.lens` with the crop's intrinsics — exact at keypoints and mesh vertices, piecewise
linear inside each triangle. ``[loss] lens = false`` falls back to the pinhole ``K`` (frames assumed undistorted).
Measured on the synthetic cohort (k1 −0.3…−0.1, infant near the image centre): the lens moves body
keypoints by 0.4 image px median, 2.6 px at the 95th percentile (0.02 / 0.11 px of a 48×36 crop).
"""

from __future__ import annotations

import dataclasses
from types import ModuleType

import numpy as np
from jaxtyping import Array, Float

from mvbench.lens import N_DIST, project_camera_frame


def crop_box(
    bbox: Float[np.ndarray, "4"] | tuple[float, float, float, float],
    padding: float = 1.25,
    aspect: float = 0.75,
) -> tuple[float, float, float, float]:
    """``bbox (x0, y0, x1, y1)`` px → padded box ``(x0, y0, w, h)`` with ``w / h = aspect``, same centre."""
    x0, y0, x1, y1 = [float(v) for v in bbox]
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    w, h = (x1 - x0) * padding, (y1 - y0) * padding
    if w / h > aspect:
        h = w / aspect
    else:
        w = h * aspect
    return cx - 0.5 * w, cy - 0.5 * h, w, h


def crop_intrinsics(
    K_full: Float[np.ndarray, "3 3"], box: tuple[float, float, float, float], size: tuple[int, int]
) -> Float[np.ndarray, "3 3"]:
    """``[3,3]`` intrinsics of the crop ``box (x0, y0, w, h)`` resampled to ``size (H, W)``."""
    x0, y0, w, h = box
    H, W = size
    sx, sy = W / w, H / h
    # u' = (u − x0)·sx − ½ (x0 the box's left edge in continuous coordinates)
    A = np.array([[sx, 0, -x0 * sx - 0.5], [0, sy, -y0 * sy - 0.5], [0, 0, 1.0]])
    return A @ np.asarray(K_full, dtype=np.float64)


def project_to_crop(
    points_cam: Float[np.ndarray | Array, "*batch 3"],
    K_crop: Float[np.ndarray | Array, "3 3"],
    dist: Float[np.ndarray | Array, " n"] | None = None,
    xp: ModuleType = np,
) -> Float[np.ndarray | Array, "*batch 2"]:
    """``[...,3]`` camera-frame mm → ``[...,2]`` crop px: the full camera's lens (``dist``, 4, 5 or
    8 OpenCV terms; None = pinhole) then the crop's intrinsics ``K_crop``.

    A crop is an affine map of the full image, ``K_crop = A · K_full``, so ``K_crop`` applied to the
    distorted normalised coordinates equals projecting into the full image and cropping. The one
    projection of the crop camera, the renderer and the synthetic teacher (numpy or ``xp=jax.numpy``).
    """
    d = xp.zeros(N_DIST, dtype=xp.asarray(K_crop).dtype) if dist is None else dist
    return project_camera_frame(points_cam, K_crop, d, xp=xp)


@dataclasses.dataclass(frozen=True)
class CropCamera:
    """A crop of a full camera image.

    Attributes:
        box: ``(x0, y0, w, h)`` in full-image px (continuous coordinates, see module docstring).
        size: ``(H, W)`` output size in px.
        K: ``[3,3]`` crop intrinsics; K_full: ``[3,3]``.
    """

    box: tuple
    size: tuple
    K: np.ndarray
    K_full: np.ndarray

    @classmethod
    def from_bbox(
        cls,
        bbox: Float[np.ndarray, "4"] | tuple[float, float, float, float],
        K_full: Float[np.ndarray, "3 3"],
        size: tuple[int, int] = (256, 192),
        padding: float = 1.25,
        aspect: float = 0.75,
    ) -> "CropCamera":
        box = crop_box(bbox, padding, aspect)
        return cls(
            box=box, size=tuple(size), K=crop_intrinsics(K_full, box, size), K_full=np.asarray(K_full, float)
        )

    @property
    def scale(self) -> float:
        """Crop px per full-image px."""
        return self.size[1] / self.box[2]

    def to_crop(self, uv_full: Float[np.ndarray, "*batch 2"]) -> Float[np.ndarray, "*batch 2"]:
        """Full-image px ``[...,2]`` → crop px."""
        x0, y0, w, h = self.box
        s = np.array([self.size[1] / w, self.size[0] / h])
        return (np.asarray(uv_full) - np.array([x0, y0])) * s - 0.5

    def to_full(self, uv_crop: Float[np.ndarray, "*batch 2"]) -> Float[np.ndarray, "*batch 2"]:
        """Crop px ``[...,2]`` → full-image px."""
        x0, y0, w, h = self.box
        s = np.array([self.size[1] / w, self.size[0] / h])
        return (np.asarray(uv_crop) + 0.5) / s + np.array([x0, y0])

    def project(
        self,
        points_cam: Float[np.ndarray | Array, "*batch 3"],
        dist: Float[np.ndarray | Array, " n"] | None = None,
        xp: ModuleType = np,
    ) -> Float[np.ndarray | Array, "*batch 2"]:
        """``[...,3]`` camera-frame mm → ``[...,2]`` crop px (with the full camera's distortion if
        given): :func:`project_to_crop` with this crop's ``K``."""
        return project_to_crop(xp.asarray(points_cam), xp.asarray(self.K), dist, xp=xp)
