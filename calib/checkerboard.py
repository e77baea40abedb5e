"""Checkerboards: ``checkerboard:COLSxROWS:SQUARE`` (COLSxROWS counts inner corners).

Detection is ``cv2.findChessboardCornersSB`` (sector-based, sub-pixel accurate). A checkerboard
is symmetric under a 180° turn, so the corner order is made canonical by the colour of the outer
square beyond corner 0: it is black on boards drawn the usual way (square (0, 0) black). Boards
with COLS + ROWS even are symmetric even in colour: use COLS + ROWS odd (e.g. 4x7, 9x6).
"""

from __future__ import annotations

import cv2
import numpy as np

from calib.boards import Board, parse_grid, parse_length, register, scale_matrix
from mvbench.errors import InputError


@register("checkerboard")
class Checkerboard(Board):
    """A checkerboard with ``cols x rows`` inner corners and ``square_mm`` squares."""

    def __init__(self, cols: int, rows: int, square_mm: float, spec: str | None = None):
        self.cols, self.rows, self.square_mm = cols, rows, square_mm
        self.spec = spec or f"checkerboard:{cols}x{rows}:{square_mm:g}"
        gx, gy = np.meshgrid(np.arange(cols), np.arange(rows))
        # corner (0, 0) sits one square in from the board's top-left edge
        self.object_points = np.stack([(gx.ravel() + 1) * square_mm, (gy.ravel() + 1) * square_mm,
                                       np.zeros(cols * rows)], axis=1)

    @classmethod
    def from_fields(cls, fields: list[str], spec: str) -> "Checkerboard":
        if len(fields) != 2:
            raise InputError(None, f"board spec {spec!r}: expected checkerboard:COLSxROWS:SQUARE")
        cols, rows = parse_grid(fields[0], spec)
        return cls(cols, rows, parse_length(fields[1], "SQUARE", spec), spec=spec)

    def detect(self, gray):
        corners = np.full((self.n_corners, 2), np.nan)
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE  # CALIB_CB_ACCURACY is 4x slower for ~no gain here
        found, pts = cv2.findChessboardCornersSB(gray, (self.cols, self.rows), flags=flags)
        if not found:
            return corners, False
        pts = np.asarray(pts, dtype=np.float64).reshape(self.rows, self.cols, 2)
        ex, ey = pts[0, -1] - pts[0, 0], pts[-1, 0] - pts[0, 0]
        if ex[0] * ey[1] - ex[1] * ey[0] < 0:
            # a mirrored order can't come from the printed face (x right, y down keeps its
            # handedness in the image); OpenCV sometimes returns one on oblique views
            pts = pts[::-1]
        score = self._parity_score(gray, pts)
        if abs(score) < 0.95:
            return corners, True  # a grid was found but the squares around it don't alternate: a shifted fit
        if score < 0:
            pts = pts[::-1, ::-1]
        corners[:] = pts.reshape(-1, 2)
        return corners, False

    def _parity_score(self, gray, pts) -> float:
        """Agreement of the grey levels at all (cols+1) x (rows+1) square centres with the expected
        pattern (square (0, 0) black), in [−1, 1]: +1 for a correct order, −1 for the 180°-turned
        order, in between when the detected grid is shifted onto the white margin."""
        gx, gy = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        H, _ = cv2.findHomography(np.stack([gx.ravel(), gy.ravel()], 1).astype(np.float64), pts.reshape(-1, 2))
        if H is None:
            return 0.0
        sx, sy = np.meshgrid(np.arange(self.cols + 1) - 0.5, np.arange(self.rows + 1) - 0.5)
        q = cv2.perspectiveTransform(np.stack([sx.ravel(), sy.ravel()], 1)[:, None].astype(np.float64), H)[:, 0]
        h, w = gray.shape
        xi = np.clip(np.round(q[:, 0]).astype(int), 0, w - 1)
        yi = np.clip(np.round(q[:, 1]).astype(int), 0, h - 1)
        vals = gray[yi, xi].astype(np.float64)
        expected = np.where((sx.ravel() + sy.ravel() + 1) % 2 == 0, -1.0, 1.0)  # −1 black, +1 white
        # classify each square against the midpoint of the two classes; a correct grid has every
        # square right (or every square wrong: turned 180°); a shifted fit gets a whole edge wrong
        mid = 0.5 * (vals[expected < 0].mean() + vals[expected > 0].mean())
        agree = np.mean(np.sign(vals - mid) == expected)
        return float(2 * agree - 1)

    def render(self, px_per_mm):
        sq = max(8, int(round(self.square_mm * px_per_mm)))
        ppm = sq / self.square_mm
        margin = sq  # a full white square around the grid, as printed boards have
        nx, ny = self.cols + 1, self.rows + 1
        iy, ix = np.mgrid[0:ny * sq, 0:nx * sq] // sq
        squares = np.where((ix + iy) % 2 == 0, 0, 255).astype(np.uint8)
        img = np.full((ny * sq + 2 * margin, nx * sq + 2 * margin), 255, np.uint8)
        img[margin:margin + ny * sq, margin:margin + nx * sq] = squares
        return img, scale_matrix(ppm, margin)
