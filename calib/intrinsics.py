"""Per-camera intrinsics: choose views that cover the image and the board tilts, then
``cv2.calibrateCamera`` (or ``cv2.fisheye.calibrate``) with the chosen distortion model.

Models (:data:`MODELS`): ``k1`` (k1 only), ``k1k2`` (k1 k2 p1 p2), ``k3`` (k1 k2 p1 p2 k3),
``rational`` (k1 k2 p1 p2 k3 k4 k5 k6) and ``fisheye`` (``cv2.fisheye``: k1 k2 k3 k4 on the angle).
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np
from jaxtyping import Float, Int

GRID = (8, 6)  # image cells (x, y) used for coverage

# model → (OpenCV calibrateCamera flags, indices of the free terms in k1 k2 p1 p2 k3 k4 k5 k6 —
# or in k1 k2 k3 k4 for the fisheye, length of the stored distortion vector)
MODELS = {
    "k1": (cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, (0,), 5),
    "k1k2": (cv2.CALIB_FIX_K3, (0, 1, 2, 3), 5),
    "k3": (0, (0, 1, 2, 3, 4), 5),
    "rational": (cv2.CALIB_RATIONAL_MODEL, (0, 1, 2, 3, 4, 5, 6, 7), 8),
    "fisheye": (None, (0, 1, 2, 3), 4),
}
FISHEYE_MIN_CORNERS = 10  # views with fewer corners are left out of cv2.fisheye.calibrate
AUTO_K3_VIEWS = 12  # the automatic model: k3 with at least this many views in every camera, else k1k2


def choose_model(model: str, views_per_camera: Sequence[int]) -> str:
    """Resolve ``"auto"``: ``k3`` when every camera has :data:`AUTO_K3_VIEWS` views or more (a
    sixth-order term needs views near the image corners to be pinned down), else ``k1k2``."""
    if model == "auto":
        return "k3" if min(views_per_camera) >= AUTO_K3_VIEWS else "k1k2"
    if model not in MODELS:
        from mvbench.errors import InputError

        raise InputError(None, f"unknown distortion model {model!r}; choose from auto, {', '.join(MODELS)}")
    return model


def cells_covered(corners: np.ndarray, size: tuple[int, int], grid: tuple[int, int] = GRID) -> np.ndarray:
    """``[..., N, 2]`` pixels (NaN allowed) → ``[..., gx * gy]`` bool: cells holding a corner."""
    w, h = size
    pts = np.asarray(corners)
    ok = np.isfinite(pts[..., 0])
    cx = np.clip((np.nan_to_num(pts[..., 0]) / w * grid[0]).astype(int), 0, grid[0] - 1)
    cy = np.clip((np.nan_to_num(pts[..., 1]) / h * grid[1]).astype(int), 0, grid[1] - 1)
    cell = cy * grid[0] + cx
    onehot = (cell[..., None] == np.arange(grid[0] * grid[1])) & ok[..., None]
    return onehot.any(axis=-2)


def coverage_fraction(corners: np.ndarray, size: tuple[int, int], grid: tuple[int, int] = (10, 10)) -> float:
    """Fraction of a ``grid`` of image cells that hold at least one detected corner (``[F, N, 2]``)."""
    return float(cells_covered(np.asarray(corners).reshape(-1, 2), size, grid).mean())


def tilt_bins(obj: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Coarse board tilt of each view, ``[F]`` ints in 0..8 (0: facing the camera; 1–8: tilted
    15–35° or more, in 4 directions), from the anisotropy of the board → image homography at the
    board's centre. Views without corners get −1."""
    F = corners.shape[0]
    out = np.full(F, -1)
    centre = obj[:, :2].mean(0)
    for f in range(F):
        ok = np.isfinite(corners[f, :, 0])
        if ok.sum() < 4:
            continue
        H, _ = cv2.findHomography(obj[ok, :2], corners[f, ok])
        if H is None:
            continue
        x = np.array([*centre, 1.0])
        w = H[2] @ x
        J = (H[:2, :2] * w - np.outer(H[:2] @ x, H[2, :2])) / w**2  # d(image)/d(board) at the centre
        U, s, _ = np.linalg.svd(J)
        tilt = np.degrees(np.arccos(np.clip(s[1] / s[0], 0, 1)))
        direction = int(((np.arctan2(U[1, 1], U[0, 1]) % np.pi) / (np.pi / 4)) % 4)
        out[f] = 0 if tilt < 15 else 1 + direction + 4 * (tilt >= 35)
    return out


def select_views(
    obj: np.ndarray, corners: np.ndarray, size: tuple[int, int], max_views: int = 40
) -> np.ndarray:
    """Greedy choice of views that cover the image cells and the tilt bins, then an even spread.

    Args:
        obj: ``[N, 3]`` board points.
        corners: ``[F, N, 2]`` detections (NaN = missing).
        size: image ``(width, height)``.
        max_views: at most this many views.

    Returns:
        Sorted indices into ``F`` of views with any corners.
    """
    has = np.where(np.isfinite(corners[..., 0]).any(-1))[0]
    if len(has) <= max_views:
        return has
    cells = cells_covered(corners[has], size)
    tilts = tilt_bins(obj, corners[has])
    n_pts = np.isfinite(corners[has, :, 0]).sum(-1)
    chosen: list[int] = []
    seen_cells = np.zeros(cells.shape[1], bool)
    seen_tilts: set[int] = set()
    while len(chosen) < max_views:
        gain = (
            (cells & ~seen_cells).sum(1) + 3.0 * np.array([t not in seen_tilts for t in tilts]) + 1e-3 * n_pts
        )
        gain[chosen] = -1
        k = int(np.argmax(gain))
        if gain[k] < 1:
            break
        chosen.append(k)
        seen_cells |= cells[k]
        seen_tilts.add(int(tilts[k]))
    rest = np.setdiff1d(np.arange(len(has)), chosen)
    n_more = max_views - len(chosen)
    if n_more > 0 and len(rest):
        chosen.extend(rest[np.unique(np.linspace(0, len(rest) - 1, n_more).round().astype(int))].tolist())
    return np.sort(has[np.array(chosen[:max_views])])


RESTART_RMS_PX = 1.0  # a first fit worse than this is retried from other starting focal lengths
RESTART_FOCALS = (0.5, 0.8, 1.2)  # starting focal lengths, in image widths


def _calibrate_once(obj, corners, size, views, model):
    """One calibration on ``views``: ``(K, dist, rms, per-view RMS [V])``."""
    flags, _, n_dist = MODELS[model]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    objs, imgs = [], []
    for f in views:
        ok = np.isfinite(corners[f, :, 0])
        objs.append(obj[ok].astype(np.float64))
        imgs.append(corners[f, ok].astype(np.float64))
    if model != "fisheye":
        o32 = [o.astype(np.float32) for o in objs]
        i32 = [i.astype(np.float32).reshape(-1, 1, 2) for i in imgs]
        rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(
            o32, i32, tuple(size), None, None, flags=flags, criteria=crit
        )
        if rms > RESTART_RMS_PX:
            # OpenCV starts the focal length from the views' homographies, which strong distortion far
            # into the image corners can send to a local minimum (f 3x too long, k2 = -10, 2.8 px); a
            # start from plausible focal lengths finds the real one (0.1 px): keep whichever fits best
            w, h = size
            for f_rel in RESTART_FOCALS:
                K0 = np.array([[f_rel * w, 0, (w - 1) / 2], [0, f_rel * w, (h - 1) / 2], [0, 0, 1.0]])
                try:
                    out = cv2.calibrateCameraExtended(
                        o32,
                        i32,
                        tuple(size),
                        K0,
                        np.zeros(max(n_dist, 5)),
                        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS,
                        criteria=crit,
                    )
                except cv2.error:
                    continue
                if out[0] < rms:
                    rms, K, dist, per_view = out[0], out[1], out[2], out[7]
        return K, dist.reshape(-1)[:n_dist].astype(np.float64), float(rms), per_view.ravel()
    fflags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    w, h = size
    K0 = np.array([[0.5 * w, 0, w / 2 - 0.5], [0, 0.5 * w, h / 2 - 0.5], [0, 0, 1.0]])
    try:
        rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
            [o.reshape(1, -1, 3) for o in objs],
            [i.reshape(1, -1, 2) for i in imgs],
            tuple(size),
            K0,
            np.zeros(4),
            flags=fflags,
            criteria=crit,
        )
    except cv2.error as exc:
        from mvbench.errors import InputError

        raise InputError(
            None,
            f"cv2.fisheye.calibrate failed ({str(exc).strip().splitlines()[-1]}); "
            "too few or too similar views for a fisheye model?",
        ) from None
    per_view = []
    for o, i, rv, tv in zip(objs, imgs, rvecs, tvecs):
        p, _ = cv2.fisheye.projectPoints(o.reshape(-1, 1, 3), rv, tv, K, dist)
        per_view.append(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - i) ** 2, 1))))
    return K, dist.reshape(-1).astype(np.float64), float(rms), np.asarray(per_view)


def calibrate_intrinsics(
    obj: np.ndarray,
    corners: np.ndarray,
    size: tuple[int, int],
    views: np.ndarray,
    model: str = "k3",
    max_rounds: int = 5,
) -> tuple[
    Float[np.ndarray, "3 3"],
    Float[np.ndarray, " n"],
    float,
    Int[np.ndarray, " V"],
    dict[int, float],
    Float[np.ndarray, " V"],
]:
    """``cv2.calibrateCamera`` (``cv2.fisheye.calibrate`` for ``fisheye``) on the chosen views,
    dropping views that don't fit.

    A single mis-detected view (a corner assigned to the wrong id) can drag the whole solution
    away, so views whose RMS exceeds ``max(1 px, 4 x median)`` are dropped and the calibration
    repeated, up to ``max_rounds`` times.

    Args:
        obj: ``[N, 3]`` board points, mm.
        corners: ``[F, N, 2]`` detections, px (NaN = missing).
        size: image ``(width, height)``.
        views: indices of the views to use.
        model: a key of :data:`MODELS`.

    Returns:
        ``(K [3, 3], dist [4|5|8], rms_px, views_kept, dropped, per_view)``; ``dropped`` maps
        each view dropped to its RMS, ``per_view`` ``[len(views_kept)]`` the kept views' RMS.
    """
    views = np.asarray(views)
    if model == "fisheye":
        # cv2.fisheye.calibrate fails on views of a few corners (its homography initialisation)
        big = views[np.isfinite(corners[views, :, 0]).sum(-1) >= FISHEYE_MIN_CORNERS]
        views = big if len(big) >= 4 else views
    dropped: dict[int, float] = {}
    for _ in range(max_rounds):
        K, dist, rms, per_view = _calibrate_once(obj, corners, size, views, model)
        bad = per_view > max(1.0, 4 * np.median(per_view))
        if not bad.any() or len(views) - bad.sum() < 4:
            break
        dropped.update({int(v): float(e) for v, e in zip(views[bad], per_view[bad])})
        views = views[~bad]
    return K, dist, float(rms), views, dropped, per_view
