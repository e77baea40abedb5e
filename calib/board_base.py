"""What every calibration target shares: the :class:`Board` interface, the registry each board
type adds itself to (:func:`register`), the spec field parsers and the edge-sharpness measure.

A board is a planar target whose corners have fixed positions ``object_points`` ``[N, 3]`` (mm,
``z = 0``, board frame: x along the columns, y along the rows, z into the printed face). The board
types (:mod:`calib.charuco`, :mod:`calib.checkerboard`) import this module; :mod:`calib.boards`
imports them and parses specs.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Callable

import numpy as np

from mvbench.errors import InputError

BOARDS: dict[str, Callable[[list[str], str], "Board"]] = {}


def register(prefix: str) -> Callable[[type[Board]], type[Board]]:
    """Class decorator: make ``prefix:...`` specs build this board via ``cls.from_fields``."""

    def deco(cls):
        BOARDS[prefix] = cls.from_fields
        return cls

    return deco


@dataclasses.dataclass
class FrameResult:
    """What the detection made of one frame.

    Attributes:
        corners: ``[N, 2]`` px, NaN rows for corners not found (all NaN: no board).
        partial: something board-like was seen but no corners came out.
        method: the detector that found the board (``""`` when none did).
        reason: why a board-like find was rejected (``""`` when it was not).
        sharpness: edge sharpness of the board region, 1/px (≈ 1 / (√(2π) σ) for an edge blurred
            by a Gaussian of σ px; NaN when no board was found) — see :func:`edge_sharpness`.
    """

    corners: np.ndarray
    partial: bool = False
    method: str = ""
    reason: str = ""
    sharpness: float = float("nan")


def edge_sharpness(gray: np.ndarray, pts: np.ndarray) -> float:
    """Sharpness of the board's edges: the 99th percentile of the gradient magnitude in the
    corners' bounding box divided by the grey-level range there (5th–95th percentile). A step of
    any contrast blurred by a Gaussian of σ px scores ≈ 1 / (√(2π) σ), whatever the lighting and
    the square size, so frames of one camera compare directly."""
    import cv2

    ok = np.isfinite(pts[:, 0])
    if ok.sum() < 2:
        return float("nan")
    h, w = gray.shape
    x0, y0 = np.floor(np.clip(pts[ok].min(0), 0, [w - 1, h - 1])).astype(int)
    x1, y1 = np.ceil(np.clip(pts[ok].max(0), 0, [w - 1, h - 1])).astype(int) + 1
    crop = gray[y0:y1, x0:x1]
    if crop.shape[0] < 4 or crop.shape[1] < 4:
        return float("nan")
    gx = cv2.Sobel(crop, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(crop, cv2.CV_32F, 0, 1, ksize=3)
    grad = cv2.magnitude(gx, gy)[1:-1, 1:-1] / 8.0  # Sobel 3x3 gives 8 x the slope
    # percentiles from histograms (grey levels are uint8; gradients binned at 1/64 grey level)
    hist = np.bincount(crop.ravel(), minlength=256).cumsum()
    lo, hi = np.searchsorted(hist, [0.05 * hist[-1], 0.95 * hist[-1]])
    g = np.minimum(grad * 64, 2**15 - 1).astype(np.int32).ravel()
    ghist = np.bincount(g).cumsum()
    g99 = np.searchsorted(ghist, 0.99 * ghist[-1]) / 64.0
    return float(g99 / max(float(hi - lo), 1.0))


class Board(abc.ABC):
    """A planar calibration target.

    Attributes:
        spec: the spec string the board was built from.
        object_points: ``[N, 3]`` corner positions in the board frame, mm (z = 0).
    """

    spec: str
    object_points: np.ndarray

    @property
    def n_corners(self) -> int:
        return int(self.object_points.shape[0])

    @abc.abstractmethod
    def detect(self, gray: np.ndarray) -> tuple[np.ndarray, bool]:
        """Find the board's corners in one image.

        Args:
            gray: ``[H, W]`` uint8 image.

        Returns:
            ``(corners, partial)``: ``corners`` is ``[N, 2]`` float64 pixels with NaN rows for
            corners not found (all NaN when the board is not found); ``partial`` is True when
            something board-like was seen but no corners came out (e.g. ChArUco markers found
            but no corner interpolated) — the sign of a spec that doesn't match the print.
        """

    def detect_frame(self, gray: np.ndarray) -> FrameResult:
        """:meth:`detect` with the detector used, a rejection reason and the sharpness."""
        corners, partial = self.detect(gray)
        found = bool(np.isfinite(corners[:, 0]).any())
        return FrameResult(
            corners,
            partial,
            "detect" if found else "",
            "",
            edge_sharpness(gray, corners) if found else float("nan"),
        )

    def neighbours(self) -> list["Board"]:
        """Boards a user may have meant instead (grid ±1, squares counted as corners, swapped):
        tried when this one is found in no frame, to say what the footage shows."""
        return []

    @abc.abstractmethod
    def render(self, px_per_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Draw the board for synthetic images.

        Returns:
            ``(image, S)``: ``image`` ``[h, w]`` uint8 (white margin included) and ``S``
            ``[3, 3]``, the map from board-frame mm ``(X, Y, 1)`` to that image's pixels.
        """

    @property
    def min_corners(self) -> int:
        """Fewest corners a view must have to be used (6: enough for a non-degenerate homography)."""
        return 6

    def usable(self, corners: np.ndarray) -> bool:
        """Whether a detection (``[N, 2]``, NaN = missing) can be used: at least
        :attr:`min_corners` corners, not all on one line of the board (a collinear set makes
        the plane → image homography degenerate)."""
        ok = np.isfinite(corners[:, 0])
        if ok.sum() < self.min_corners:
            return False
        xy = self.object_points[ok, :2]
        s = np.linalg.svd(xy - xy.mean(0), compute_uv=False)
        return bool(s[1] > 0.05 * s[0])


def parse_grid(text: str, spec: str) -> tuple[int, int]:
    """``"7x5"`` → ``(7, 5)``; raises :class:`InputError` quoting ``spec`` otherwise."""
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(None, f"board spec {spec!r}: expected COLSxROWS like 7x5, got {text!r}") from None
    if cols < 2 or rows < 2:
        raise InputError(None, f"board spec {spec!r}: grid {text!r} is too small")
    return cols, rows


def parse_length(text: str, what: str, spec: str) -> float:
    """A positive length in mm, or :class:`InputError`."""
    try:
        val = float(text)
    except ValueError:
        raise InputError(None, f"board spec {spec!r}: {what} must be a number in mm, got {text!r}") from None
    if not val > 0:
        raise InputError(None, f"board spec {spec!r}: {what} must be positive")
    return val


def scale_matrix(px_per_mm: float, offset_px: float) -> np.ndarray:
    """Board mm → drawing pixels for a drawing whose board origin lies ``offset_px`` in
    (pixel centres at integers, so a board edge at pixel boundary ``b`` is at ``b - 0.5``)."""
    return np.array([[px_per_mm, 0, offset_px - 0.5], [0, px_per_mm, offset_px - 0.5], [0, 0, 1.0]])
