"""Overlays: detections, the reprojected 3D reference and their residuals drawn per camera.

The picture a researcher looks at before trusting a reference: for one frame, every camera's image
(the video frame when there is one, else a blank canvas of the image size) with the 2D detections
(hollow circles), the reference reprojected through the full lens model (filled dots) and a line
from each detection to its reprojection coloured by its length (green < 5 px, yellow ≈ 10 px,
red ≥ 20 px), tiled into one image. With several people per camera, the subject's detections are
drawn so and every other person's as small magenta crosses (no residuals: they are not the
reference's body). Drawing is OpenCV's; the arrays come from the caller.
"""

from __future__ import annotations

import math

import numpy as np

GOOD_PX, BAD_PX = 5.0, 20.0  # residual colours: green below GOOD_PX, red from BAD_PX
DETECTION_BGR = (255, 200, 0)
REFERENCE_BGR = (255, 255, 255)
OTHER_BGR = (255, 0, 255)  # people other than the subject


def residual_bgr(error_px: np.ndarray) -> np.ndarray:
    """``[N]`` residual lengths (px) → ``[N, 3]`` uint8 BGR: green → yellow → red between
    ``GOOD_PX`` and ``BAD_PX`` (linear in the error)."""
    t = np.clip((np.asarray(error_px, dtype=np.float64) - GOOD_PX) / (BAD_PX - GOOD_PX), 0.0, 1.0)
    red = np.clip(2.0 * t, 0.0, 1.0)
    green = np.clip(2.0 * (1.0 - t), 0.0, 1.0)
    return np.stack([np.zeros_like(t), green * 255, red * 255], axis=-1).round().astype(np.uint8)


def draw_camera(image: np.ndarray, detections: np.ndarray, reprojected: np.ndarray, conf_gate: float = 0.5,
                label: str = "", scale: float = 1.0, others: np.ndarray | None = None) -> np.ndarray:
    """Draw one camera's overlay (in place) and return it.

    Args:
        image: ``[H, W, 3]`` uint8 BGR.
        detections: ``[J, 3]`` x px, y px, confidence (NaN / below ``conf_gate``: not drawn).
        reprojected: ``[J, 2]`` the reference reprojected into this camera, px (NaN: no point).
        conf_gate: detections below it are not drawn.
        label: text drawn in the top-left corner.
        scale: marker and text size relative to a 1920-px-wide image.
        others: ``[K, J, 3]`` the other people's detections in this camera (``OTHER_BGR`` crosses).
    """
    import cv2

    r = max(2, int(round(5 * scale)))
    th = max(1, int(round(2 * scale)))
    det = np.asarray(detections, dtype=np.float64)
    rep = np.asarray(reprojected, dtype=np.float64)
    ok_d = np.isfinite(det).all(-1) & (det[:, 2] >= conf_gate)
    ok_r = np.isfinite(rep).all(-1)
    both = ok_d & ok_r
    err = np.where(both, np.linalg.norm(np.where(both[:, None], det[:, :2] - rep, 0.0), axis=-1), np.nan)
    colours = residual_bgr(np.nan_to_num(err))
    for j in np.flatnonzero(both):  # a few hundred joints per camera: OpenCV draws one primitive per call
        cv2.line(image, _pt(det[j]), _pt(rep[j]), tuple(int(v) for v in colours[j]), th, cv2.LINE_AA)
    for j in np.flatnonzero(ok_r):
        cv2.circle(image, _pt(rep[j]), max(1, r // 2), REFERENCE_BGR, -1, cv2.LINE_AA)
    for j in np.flatnonzero(ok_d):
        cv2.circle(image, _pt(det[j]), r, DETECTION_BGR, th, cv2.LINE_AA)
    n_others = 0
    for person in (np.zeros((0,) + det.shape) if others is None else np.asarray(others, dtype=np.float64)):
        ok_o = np.isfinite(person).all(-1) & (person[:, 2] >= conf_gate)
        n_others += bool(ok_o.any())
        for j in np.flatnonzero(ok_o):
            cv2.drawMarker(image, _pt(person[j]), OTHER_BGR, cv2.MARKER_TILTED_CROSS, 2 * r, th, cv2.LINE_AA)
    if n_others:
        label = f"{label}  (+{n_others} other {'person' if n_others == 1 else 'people'})" if label else label
    if label:
        med = np.nanmedian(err) if both.any() else np.nan
        text = f"{label}  median residual {med:.1f} px" if np.isfinite(med) else label
        fs = 1.2 * scale
        cv2.putText(image, text, (int(20 * scale), int(50 * scale)), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0),
                    th + 3, cv2.LINE_AA)
        cv2.putText(image, text, (int(20 * scale), int(50 * scale)), cv2.FONT_HERSHEY_SIMPLEX, fs,
                    (255, 255, 255), th, cv2.LINE_AA)
    return image


def _pt(xy) -> tuple[int, int]:
    # cv2 draws at integer pixels; 4 bits of sub-pixel precision would need shift= and scaling
    return int(round(float(xy[0]))), int(round(float(xy[1])))


def tile(images: list[np.ndarray], tile_width: int = 960, columns: int | None = None) -> np.ndarray:
    """Resize each image to ``tile_width`` wide (aspect kept, height of the first) and tile them
    row-major into ``columns`` (default ⌈√n⌉) columns on black."""
    import cv2

    n = len(images)
    cols = columns or max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    h0, w0 = images[0].shape[:2]
    th = int(round(tile_width * h0 / w0))
    out = np.zeros((rows * th, cols * tile_width, 3), dtype=np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        out[r * th:(r + 1) * th, c * tile_width:(c + 1) * tile_width] = cv2.resize(
            im, (tile_width, th), interpolation=cv2.INTER_AREA)
    return out


def read_video_frame(path, frame: int) -> np.ndarray | None:
    """Frame ``frame`` of a video as BGR uint8, or None when the file cannot be read or is shorter."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return None
        cap.set(cv2.CAP_PROP_POS_FRAMES, int(frame))
        ok, img = cap.read()
        return img if ok else None
    finally:
        cap.release()


def overlay_frame(rig, detections: np.ndarray, points: np.ndarray, backgrounds: list, conf_gate: float = 0.5,
                  labels: list[str] | None = None, tile_width: int = 960, others: list | None = None) -> np.ndarray:
    """One tiled overlay image of a frame.

    Args:
        rig: :class:`mvbench.Rig`.
        detections: ``[C, J, 3]`` 2D detections drawn and compared (x, y px, confidence).
        points: ``[J, 3]`` the 3D reference, world mm (NaN: none).
        backgrounds: C images (BGR uint8) or None for a black canvas of the camera's image size.
        conf_gate: detections below it are not drawn.
        labels: per-camera labels (default: the camera names).
        tile_width: width of each camera's tile, px.
        others: per camera ``[K, J, 3]`` the other people's detections (or None).

    Returns:
        ``[H, W, 3]`` uint8 BGR.
    """
    with np.errstate(all="ignore"):
        rep = rig.project(np.asarray(points, dtype=np.float64))  # [C, J, 2]
    images = []
    for c, cam in enumerate(rig.cameras):
        w, h = (int(v) for v in cam.size)
        bg = backgrounds[c]
        img = np.zeros((h, w, 3), dtype=np.uint8) if bg is None else np.ascontiguousarray(bg[:h, :w]).copy()
        if img.shape[:2] != (h, w):  # a video smaller than the calibration's image: pad
            pad = np.zeros((h, w, 3), dtype=np.uint8)
            pad[:img.shape[0], :img.shape[1]] = img
            img = pad
        label = (labels[c] if labels else cam.name)
        images.append(draw_camera(img, detections[c], rep[c], conf_gate, label, scale=w / 1920.0,
                                  others=None if others is None else others[c]))
    return tile(images, tile_width)
