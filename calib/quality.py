"""How well a camera's calibration holds across its image: how much of the image the board covered,
whether it reached the image corners (where the lens model is otherwise extrapolated), and the
reprojection residuals per image region (the lens's quality across the field).
"""

from __future__ import annotations

import cv2
import numpy as np
from jaxtyping import Float

CORNER_FRACTION = 0.1  # an image corner is "reached" when a board corner lies within 10 % of w and h of it
REGIONS = (3, 3)  # image regions (x, y) of the residual table
CORNER_NAMES = ("top-left", "top-right", "bottom-left", "bottom-right")


def covered_area(corners: Float[np.ndarray, "*batch 2"], size: tuple[int, int]) -> float:
    """The share of the image inside the convex hull of every detected corner (NaN rows ignored)."""
    pts = np.asarray(corners, np.float64).reshape(-1, 2)
    pts = pts[np.isfinite(pts[:, 0])]
    if len(pts) < 3:
        return 0.0
    hull = cv2.convexHull(pts.astype(np.float32))
    return float(cv2.contourArea(hull) / (size[0] * size[1]))


def corners_missed(
    corners: Float[np.ndarray, "*batch 2"], size: tuple[int, int], fraction: float = CORNER_FRACTION
) -> list[str]:
    """The image corners (:data:`CORNER_NAMES`) no detected corner came within ``fraction`` of the
    width and height of."""
    pts = np.asarray(corners, np.float64).reshape(-1, 2)
    pts = pts[np.isfinite(pts[:, 0])]
    w, h = size
    left, right = pts[:, 0] < fraction * w, pts[:, 0] > (1 - fraction) * w
    top, bottom = pts[:, 1] < fraction * h, pts[:, 1] > (1 - fraction) * h
    hit = [(top & left).any(), (top & right).any(), (bottom & left).any(), (bottom & right).any()]
    return [name for name, ok in zip(CORNER_NAMES, hit) if not ok]


def coverage_warning(name: str, missed: list[str]) -> str:
    """The warning for a camera whose board never reached some image corners ("" when none)."""
    if not missed:
        return ""
    return (
        f"camera {name}: the board never reached the image's {', '.join(missed)} corner(s); the lens model is "
        "extrapolated there (film the board into every corner of each camera's image)"
    )


def region_rms(
    points: Float[np.ndarray, "m 2"],
    residuals: Float[np.ndarray, "m 2"],
    size: tuple[int, int],
    regions: tuple[int, int] = REGIONS,
) -> tuple[np.ndarray, np.ndarray]:
    """RMS reprojection residual (px) of the observations in each image region.

    Args:
        points: ``[M, 2]`` observed pixels. residuals: ``[M, 2]`` projected − observed, px.
        size: image ``(width, height)``. regions: ``(nx, ny)`` regions across x and y.

    Returns:
        ``(rms [ny, nx], counts [ny, nx])``; NaN RMS where a region holds no observation.
    """
    pts = np.asarray(points, np.float64)
    res = np.asarray(residuals, np.float64)
    ok = np.isfinite(pts).all(1) & np.isfinite(res).all(1)
    nx, ny = regions
    ix = np.clip((pts[ok, 0] / size[0] * nx).astype(int), 0, nx - 1)
    iy = np.clip((pts[ok, 1] / size[1] * ny).astype(int), 0, ny - 1)
    cell = iy * nx + ix
    sq = np.sum(res[ok] ** 2, 1)
    counts = np.bincount(cell, minlength=nx * ny)
    total = np.bincount(cell, weights=sq, minlength=nx * ny)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.where(counts > 0, np.sqrt(total / np.maximum(counts, 1)), np.nan)
    return rms.reshape(ny, nx), counts.reshape(ny, nx)


def view_residuals(
    obj: Float[np.ndarray, "n 3"],
    corners: Float[np.ndarray, "f n 2"],
    K: Float[np.ndarray, "3 3"],
    dist: Float[np.ndarray, " k"],
    fisheye: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``(observed [M, 2], residuals [M, 2])`` of one camera's views under its intrinsics, each
    view's board pose solved by PnP (for calibrations without a bundle adjustment)."""
    from calib.extrinsics import board_poses
    from mvbench.camera import Camera

    R, t, ok = board_poses(obj, corners, K, dist, fisheye=fisheye)
    cam = Camera("view", (0, 0), K, dist, np.eye(3), np.zeros(3), fisheye=fisheye)
    f, n = np.nonzero(np.isfinite(corners[..., 0]) & ok[:, None])
    if not len(f):
        return np.zeros((0, 2)), np.zeros((0, 2))
    X = np.einsum("mij,mj->mi", R[f], obj[n]) + t[f]  # camera frame = world of the identity camera
    return corners[f, n], cam.project(X) - corners[f, n]
