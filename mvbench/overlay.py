"""Overlays: detections, the reprojected 3D reference and their residuals drawn per camera.

The picture a researcher looks at before trusting a reference: for one frame, every camera's image
(the video frame when there is one, else a blank canvas of the image size) with the 2D detections
(rings joined by the layout's bones), the reference reprojected through the full lens model (white
dots and bones) and a line from each detection to its reprojection coloured by its length (green
< 5 px, yellow ≈ 12 px, red ≥ 20 px), tiled into one image with a legend strip below. Each tile's
caption, on a dark backing box, names the camera and its median residual in the same colours, and
the tile's border takes that colour: a camera that disagrees with the others stands out. With
several people per camera, the subject's detections are drawn so and every other person's as
magenta crosses and bones (no residuals: they are not the reference's body). Markers and text keep
their size on the tile whatever the camera's resolution. Drawing is OpenCV's; the arrays come from
the caller.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from jaxtyping import Float, Int, UInt8

GOOD_PX, BAD_PX = 5.0, 20.0  # residual colours: green below GOOD_PX, red from BAD_PX
DETECTION_BGR = (255, 200, 0)
REFERENCE_BGR = (255, 255, 255)
OTHER_BGR = (255, 0, 255)  # people other than the subject
CAPTION_BOX_BGR = (32, 32, 32)
MARKER_PX = 5.0  # detection ring radius on the tile, px
LINE_PX = 1.5  # bone and residual line width on the tile, px
BORDER_PX = 3  # the tile border in the camera's agreement colour


def residual_bgr(error_px: np.ndarray) -> np.ndarray:
    """``[N]`` residual lengths (px) → ``[N, 3]`` uint8 BGR: green → yellow → red between
    ``GOOD_PX`` and ``BAD_PX`` (linear in the error)."""
    t = np.clip((np.asarray(error_px, dtype=np.float64) - GOOD_PX) / (BAD_PX - GOOD_PX), 0.0, 1.0)
    red = np.clip(2.0 * t, 0.0, 1.0)
    green = np.clip(2.0 * (1.0 - t), 0.0, 1.0)
    return np.stack([np.zeros_like(t), green * 255, red * 255], axis=-1).round().astype(np.uint8)


def _bgr(colour) -> tuple[int, int, int]:
    return tuple(int(v) for v in colour)


def residuals_px(
    detections: Float[np.ndarray, "joints 3"],
    reprojected: Float[np.ndarray, "joints 2"],
    conf_gate: float = 0.5,
) -> Float[np.ndarray, " joints"]:
    """Distance (px) of each detection (confidence ≥ ``conf_gate``) from its reprojection; NaN where
    either is missing."""
    det = np.asarray(detections, dtype=np.float64)
    rep = np.asarray(reprojected, dtype=np.float64)
    both = np.isfinite(det).all(-1) & (det[:, 2] >= conf_gate) & np.isfinite(rep).all(-1)
    return np.where(both, np.linalg.norm(np.where(both[:, None], det[:, :2] - rep, 0.0), axis=-1), np.nan)


def _bones(image, xy: np.ndarray, ok: np.ndarray, bones, colour, thickness: int) -> None:
    import cv2

    for a, b in np.zeros((0, 2), np.int64) if bones is None else np.asarray(bones, np.int64):
        if ok[a] and ok[b]:
            cv2.line(image, _pt(xy[a]), _pt(xy[b]), colour, thickness, cv2.LINE_AA)


def draw_camera(
    image: np.ndarray,
    detections: np.ndarray,
    reprojected: np.ndarray,
    conf_gate: float = 0.5,
    label: str = "",
    scale: float = 1.0,
    others: np.ndarray | None = None,
    bones: np.ndarray | None = None,
) -> np.ndarray:
    """Draw one camera's overlay (in place) and return it.

    Args:
        image: ``[H, W, 3]`` uint8 BGR.
        detections: ``[J, 3]`` x px, y px, confidence (NaN / below ``conf_gate``: not drawn).
        reprojected: ``[J, 2]`` the reference reprojected into this camera, px (NaN: no point).
        conf_gate: detections below it are not drawn.
        label: a caption drawn in the top-left corner (:func:`caption`; ``overlay_frame`` draws
            its captions on the tiles instead).
        scale: image px per output px: markers are ``MARKER_PX · scale`` image px, so they keep
            their size once the image is shrunk by ``scale``.
        others: ``[K, J, 3]`` the other people's detections in this camera (``OTHER_BGR`` crosses).
        bones: ``[B, 2]`` keypoint index pairs joined by lines (the layout's :attr:`~mvbench.layouts.Layout.bones`).
    """
    import cv2

    r = max(2, int(round(MARKER_PX * scale)))
    th = max(1, int(round(LINE_PX * scale)))
    det = np.asarray(detections, dtype=np.float64)
    rep = np.asarray(reprojected, dtype=np.float64)
    ok_d = np.isfinite(det).all(-1) & (det[:, 2] >= conf_gate)
    ok_r = np.isfinite(rep).all(-1)
    err = residuals_px(det, rep, conf_gate)
    both = np.isfinite(err)
    colours = residual_bgr(np.nan_to_num(err))
    for person in np.zeros((0,) + det.shape) if others is None else np.asarray(others, dtype=np.float64):
        ok_o = np.isfinite(person).all(-1) & (person[:, 2] >= conf_gate)
        _bones(image, person, ok_o, bones, OTHER_BGR, th)
        for j in np.flatnonzero(ok_o):
            cv2.drawMarker(image, _pt(person[j]), OTHER_BGR, cv2.MARKER_TILTED_CROSS, 2 * r, th, cv2.LINE_AA)
    _bones(image, rep, ok_r, bones, REFERENCE_BGR, max(1, th // 2))
    _bones(image, det, ok_d, bones, DETECTION_BGR, th)
    for j in np.flatnonzero(both):  # a few hundred joints per camera: OpenCV draws one primitive per call
        cv2.line(image, _pt(det[j]), _pt(rep[j]), _bgr(colours[j]), th, cv2.LINE_AA)
    for j in np.flatnonzero(ok_r):
        cv2.circle(image, _pt(rep[j]), max(1, r // 2), REFERENCE_BGR, -1, cv2.LINE_AA)
    for j in np.flatnonzero(ok_d):
        cv2.circle(image, _pt(det[j]), r, DETECTION_BGR, th, cv2.LINE_AA)
    if label:
        caption(image, camera_caption(label, err, others, conf_gate), _agreement_bgr(err), font_px=24 * scale)
    return image


def _agreement_bgr(err: np.ndarray) -> tuple[int, int, int] | None:
    """The camera's colour: its median residual's (None when nothing is compared)."""
    return _bgr(residual_bgr(np.array([np.nanmedian(err)]))[0]) if np.isfinite(err).any() else None


def camera_caption(label: str, err: np.ndarray, others: np.ndarray | None, conf_gate: float = 0.5) -> list:
    """``[(text, colour)]`` of a tile's caption: the label, the number of other people, the median
    residual in its colour."""
    parts = [(label, (255, 255, 255))]
    if others is not None:
        o = np.asarray(others, dtype=np.float64)
        n = int((np.isfinite(o).all(-1) & (o[..., 2] >= conf_gate)).any(-1).sum()) if o.size else 0
        if n:
            parts.append((f"  +{n} other {'person' if n == 1 else 'people'}", OTHER_BGR))
    if np.isfinite(err).any():
        parts += [
            ("  median residual ", (255, 255, 255)),
            (f"{np.nanmedian(err):.1f} px", _agreement_bgr(err)),
        ]
    return parts


def caption(image: np.ndarray, parts: list, colour=None, font_px: float = 14.0) -> np.ndarray:
    """Draw ``parts`` (``[(text, BGR)]``, left to right) in the top-left corner on a dark backing
    box, ``font_px`` tall, and (with ``colour``) a ``BORDER_PX`` border round the image in that colour."""
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    fs = font_px / 22.0  # Hershey simplex: ~22 px cap height at scale 1
    th = max(1, int(round(fs * 1.6)))
    pad = max(2, int(round(font_px * 0.35)))
    sizes = [cv2.getTextSize(t, font, fs, th) for t, _ in parts]
    width = sum(w for (w, _), _ in sizes)
    height = max(h + b for (_, h), b in sizes)
    if colour is not None:
        b = max(1, int(round(BORDER_PX * font_px / 14.0)))
        cv2.rectangle(image, (0, 0), (image.shape[1] - 1, image.shape[0] - 1), _bgr(colour), b)
    x0, y0 = pad + BORDER_PX, pad + BORDER_PX
    cv2.rectangle(image, (x0 - pad, y0 - pad), (x0 + width + pad, y0 + height + pad), CAPTION_BOX_BGR, -1)
    x = x0
    for (text, c), ((w, h), _) in zip(parts, sizes):
        cv2.putText(image, text, (x, y0 + h), font, fs, _bgr(c), th, cv2.LINE_AA)
        x += w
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
    th = _tile_height(images[0], tile_width)
    out = np.zeros((rows * th, cols * tile_width, 3), dtype=np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        out[r * th : (r + 1) * th, c * tile_width : (c + 1) * tile_width] = (
            im
            if im.shape[:2] == (th, tile_width)
            else cv2.resize(im, (tile_width, th), interpolation=cv2.INTER_AREA)
        )
    return out


def _tile_height(image: np.ndarray, tile_width: int) -> int:
    h0, w0 = image.shape[:2]
    return int(round(tile_width * h0 / w0))


def legend(
    width: int, detection_name: str = "detections", others: bool = False, font_px: float = 14.0
) -> UInt8[np.ndarray, "h width 3"]:
    """A strip ``width`` px wide that says what the marks are: the detections' rings and bones, the
    reprojected reference's dots and bones, the residual colours (which also colour each tile's
    border and median), and (``others``) the other people's crosses. Items wrap onto more rows."""
    import cv2

    font, fs = cv2.FONT_HERSHEY_SIMPLEX, font_px / 22.0
    th = max(1, int(round(fs * 1.6)))
    glyph, gap, pad = (
        int(round(2.2 * font_px)),
        int(round(1.5 * font_px)),
        int(round(0.6 * font_px + MARKER_PX)),
    )
    row_h = int(round(2.0 * font_px))
    r = max(2, int(round(MARKER_PX)))
    items = [
        ("detection", f"{detection_name} 2D" + (" (the subject)" if others else "")),
        ("reference", "3D reference, reprojected"),
        (
            "residual",
            f"residual, green < {GOOD_PX:g} px to red >= {BAD_PX:g} px (tile border: the camera's median)",
        ),
    ]
    if others:
        items.append(("other", "other people"))
    placed, x, y = [], pad, 0
    for kind, text in items:
        w = glyph + pad + cv2.getTextSize(text, font, fs, th)[0][0]
        if x > pad and x + w > width - pad:
            x, y = pad, y + 1
        placed.append((kind, text, x, y))
        x += w + gap
    out = np.zeros(((placed[-1][3] + 1) * row_h + pad, width, 3), np.uint8)
    for kind, text, x, row in placed:
        cy = row * row_h + row_h // 2 + pad // 2
        a, b = (x, cy), (x + glyph, cy)
        if kind == "detection":
            cv2.line(out, a, b, DETECTION_BGR, 2, cv2.LINE_AA)
            for p in (a, b):
                cv2.circle(out, p, r, DETECTION_BGR, 2, cv2.LINE_AA)
        elif kind == "reference":
            cv2.line(out, a, b, REFERENCE_BGR, 2, cv2.LINE_AA)
            for p in (a, b):
                cv2.circle(out, p, max(1, r // 2), REFERENCE_BGR, -1, cv2.LINE_AA)
        elif kind == "residual":
            ramp = residual_bgr(np.linspace(GOOD_PX - 2.0, BAD_PX + 2.0, glyph))
            out[cy - 2 : cy + 3, x : x + glyph] = ramp[None]
        else:
            for p in (a, b):
                cv2.drawMarker(out, p, OTHER_BGR, cv2.MARKER_TILTED_CROSS, 2 * r, 2, cv2.LINE_AA)
            cv2.line(out, a, b, OTHER_BGR, 2, cv2.LINE_AA)
        cv2.putText(
            out,
            text,
            (x + glyph + pad, cy + int(round(font_px / 2))),
            font,
            fs,
            (230, 230, 230),
            th,
            cv2.LINE_AA,
        )
    return out


@dataclasses.dataclass(frozen=True)
class OverlayStyle:
    """How :func:`overlay_frame` draws a frame.

    Attributes:
        conf_gate: detections below this confidence are not drawn.
        tile_width: width of each camera's tile, px.
        labels: per-camera labels (None: the camera names).
        bones: ``[B, 2]`` keypoint index pairs joined by lines (the layout's bones; None: none).
        detection_name: what the detections are, for the legend (a source or model name).
    """

    conf_gate: float = 0.5
    tile_width: int = 960
    labels: list[str] | None = None
    bones: Int[np.ndarray, "bones 2"] | None = None
    detection_name: str = "detections"


def overlay_frame(
    rig,
    detections: np.ndarray,
    points: np.ndarray,
    backgrounds: list,
    style: OverlayStyle = OverlayStyle(),
    others: list | None = None,
) -> np.ndarray:
    """One tiled overlay image of a frame, with its legend strip below the tiles.

    Args:
        rig: :class:`mvbench.Rig`.
        detections: ``[C, J, 3]`` 2D detections drawn and compared (x, y px, confidence).
        points: ``[J, 3]`` the 3D reference, world mm (NaN: none).
        backgrounds: C images (BGR uint8) or None for a black canvas of the camera's image size.
        style: the gate, tile width, labels, bones and legend name (:class:`OverlayStyle`).
        others: per camera ``[K, J, 3]`` the other people's detections (or None).

    Returns:
        ``[H, W, 3]`` uint8 BGR.
    """
    import cv2

    conf_gate, tile_width, labels, bones = style.conf_gate, style.tile_width, style.labels, style.bones
    with np.errstate(all="ignore"):
        rep = rig.project(np.asarray(points, dtype=np.float64))  # [C, J, 2]
    w0, h0 = (int(v) for v in rig.cameras[0].size)
    th = int(round(tile_width * h0 / w0))
    font_px = float(np.clip(tile_width / 60.0, 9.0, 18.0))
    tiles, any_others = [], False
    for c, cam in enumerate(rig.cameras):
        w, h = (int(v) for v in cam.size)
        bg = backgrounds[c]
        img = np.zeros((h, w, 3), dtype=np.uint8) if bg is None else np.ascontiguousarray(bg[:h, :w]).copy()
        if img.shape[:2] != (h, w):  # a video smaller than the calibration's image: pad
            pad = np.zeros((h, w, 3), dtype=np.uint8)
            pad[: img.shape[0], : img.shape[1]] = img
            img = pad
        mine = None if others is None else others[c]
        any_others |= mine is not None and np.isfinite(np.asarray(mine, dtype=np.float64)).any()
        draw_camera(img, detections[c], rep[c], conf_gate, scale=w / tile_width, others=mine, bones=bones)
        small = cv2.resize(img, (tile_width, th), interpolation=cv2.INTER_AREA)
        err = residuals_px(detections[c], rep[c], conf_gate)
        caption(
            small,
            camera_caption(labels[c] if labels else cam.name, err, mine, conf_gate),
            _agreement_bgr(err),
            font_px=font_px,
        )
        tiles.append(small)
    grid = tile(tiles, tile_width)
    return np.concatenate([grid, legend(grid.shape[1], style.detection_name, any_others, font_px)], axis=0)
