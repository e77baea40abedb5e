"""Checkerboards: ``checkerboard:COLSxROWS:SQUARE`` (COLSxROWS counts inner corners).

Detection is a cascade per frame, first success wins (the detector is recorded per frame):

1. ``sb`` — ``cv2.findChessboardCornersSB`` (sector based, sub-pixel accurate), full resolution;
2. ``classic-scaled`` — for frames over :data:`SCALED_MAX_SIDE` px, the classic
   ``cv2.findChessboardCorners`` (adaptive threshold + normalised image + fast check) on a copy
   downscaled to that size, its corners mapped back to full resolution and refined there by
   ``cornerSubPix``;
3. ``classic`` — for smaller frames the classic detector at full resolution, then ``cornerSubPix``.

(The classic detector's cost on a frame where it fails grows steeply with the image size — ~4 s
at 960x540 for a wrong grid size on a busy machine, 5x less at 640 px — hence one classic pass
per frame, on at most :data:`SCALED_MAX_SIDE` px. 1280 px rather than 960 px: on Pose2Sim's
real 1088x1920 photos it finds the board in 25 of 28 photos against 23.)

On real photographs (oblique views, blur, uneven light) the classic detector finds boards the
sector-based one misses, and the other way round on some synthetic frames.

A checkerboard is symmetric under a 180° turn, so every detector's corner order is made canonical
by the colour of the outer square beyond corner 0 (black on boards drawn the usual way, square
(0, 0) black); a mirrored order (which the printed face can't produce) is flipped first. Boards
with COLS + ROWS even are symmetric even in colour: use COLS + ROWS odd (e.g. 4x7, 9x6). A corner
set that is folded (cells of both orientations), whose outline is not convex, or whose spacing
jumps between neighbouring squares is rejected with the reason, and the next detector is tried.
"""

from __future__ import annotations

import cv2
import numpy as np
from jaxtyping import Float, UInt8

from calib.board_base import (
    Board,
    FrameResult,
    edge_sharpness,
    parse_grid,
    parse_length,
    register,
    scale_matrix,
)
from mvbench.errors import InputError

SCALED_MAX_SIDE = 1280  # the classic detector's downscaled copy: longest side, px
MAX_SPACING_RATIO = 1.8  # neighbouring squares' sides differ by less than this in any real view
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


@register("checkerboard")
class Checkerboard(Board):
    """A checkerboard with ``cols x rows`` inner corners and ``square_mm`` squares."""

    def __init__(self, cols: int, rows: int, square_mm: float, spec: str | None = None):
        self.cols, self.rows, self.square_mm = cols, rows, square_mm
        self.spec = spec or f"checkerboard:{cols}x{rows}:{square_mm:g}"
        gx, gy = np.meshgrid(np.arange(cols), np.arange(rows))
        # corner (0, 0) sits one square in from the board's top-left edge
        self.object_points = np.stack(
            [(gx.ravel() + 1) * square_mm, (gy.ravel() + 1) * square_mm, np.zeros(cols * rows)], axis=1
        )

    @classmethod
    def from_fields(cls, fields: list[str], spec: str) -> "Checkerboard":
        if len(fields) != 2:
            raise InputError(None, f"board spec {spec!r}: expected checkerboard:COLSxROWS:SQUARE")
        cols, rows = parse_grid(fields[0], spec)
        return cls(cols, rows, parse_length(fields[1], "SQUARE", spec), spec=spec)

    def neighbours(self) -> list[Board]:
        # a rows x cols spec finds the same boards as cols x rows (the detector accepts either
        # orientation), so the swap is no alternative here; squares counted instead of inner
        # corners is the (-1, -1) neighbour
        out = []
        for dc, dr in ((-1, -1), (-1, 0), (0, -1), (1, 0), (0, 1), (1, 1), (-1, 1), (1, -1)):
            c, r = self.cols + dc, self.rows + dr
            if c >= 2 and r >= 2:
                out.append(Checkerboard(c, r, self.square_mm))
        return out

    def other_side(self, corners: Float[np.ndarray, "*batch N 2"]) -> Float[np.ndarray, "*batch N 2"]:
        """The labelling of detected corners (``[..., N, 2]``) as seen from the board's other side: the
        grid reversed along the axis whose reversal keeps the square colours (the rows when ROWS is
        even, else the columns) — what the front shows of the board flipped over, which a view from
        behind cannot be told from in one image (:func:`calib.extrinsics.choose_sides` tells them
        apart across cameras)."""
        g = np.asarray(corners).reshape(*np.shape(corners)[:-2], self.rows, self.cols, 2)
        g = g[..., ::-1, :, :] if self.rows % 2 == 0 else g[..., :, ::-1, :]
        return g.reshape(np.shape(corners))

    def detect(self, gray: UInt8[np.ndarray, "H W"]) -> tuple[Float[np.ndarray, "N 2"], bool]:
        res = self.detect_frame(gray)
        return res.corners, res.partial

    def detect_frame(self, gray: UInt8[np.ndarray, "H W"]) -> FrameResult:
        corners = np.full((self.n_corners, 2), np.nan)
        reasons = []
        for method, pts in self._candidates(gray):
            pts = np.asarray(pts, dtype=np.float64).reshape(self.rows, self.cols, 2)
            ex, ey = pts[0, -1] - pts[0, 0], pts[-1, 0] - pts[0, 0]
            if ex[0] * ey[1] - ex[1] * ey[0] < 0:
                pts = pts[::-1]  # a mirrored order can't come from the printed face
            why = implausible_grid(pts)
            if why:
                reasons.append(f"{method}: {why}")
                continue
            score = self._parity_score(gray, pts)
            if abs(score) < 0.95:  # the squares around the grid don't alternate: a shifted fit
                reasons.append(f"{method}: squares around the grid don't alternate (a shifted fit)")
                continue
            if score < 0:
                pts = pts[::-1, ::-1]
            corners[:] = pts.reshape(-1, 2)
            return FrameResult(corners, False, method, "", edge_sharpness(gray, corners))
        return FrameResult(corners, bool(reasons), "", "; ".join(reasons))

    def _candidates(self, gray):
        """Yield ``(method, [rows*cols, 2] corners)`` from each detector of the cascade that finds a grid."""
        size = (self.cols, self.rows)
        # CALIB_CB_ACCURACY is 4x slower for ~no gain here
        found, pts = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found:
            yield "sb", pts
        h, w = gray.shape
        scale = SCALED_MAX_SIDE / max(h, w)
        if scale < 0.9:
            small = cv2.resize(gray, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
            found, pts = cv2.findChessboardCorners(small, size, flags=CLASSIC_FLAGS)
            if found:
                sx, sy = w / small.shape[1], h / small.shape[0]
                full = (pts.reshape(-1, 2).astype(np.float64) + 0.5) * [sx, sy] - 0.5  # pixel centres
                yield "classic-scaled", self._refine(gray, full)
        else:
            found, pts = cv2.findChessboardCorners(gray, size, flags=CLASSIC_FLAGS)
            if found:
                yield "classic", self._refine(gray, pts.reshape(-1, 2).astype(np.float64))

    def _refine(self, gray, pts):
        """``cornerSubPix`` with a window of a quarter of the smallest square side (2–12 px)."""
        grid = pts.reshape(self.rows, self.cols, 2)
        side = min(
            np.linalg.norm(np.diff(grid, axis=0), axis=-1).min() if self.rows > 1 else np.inf,
            np.linalg.norm(np.diff(grid, axis=1), axis=-1).min() if self.cols > 1 else np.inf,
        )
        half = int(np.clip(side / 4, 2, 12))
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
        out = cv2.cornerSubPix(gray, pts.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1), crit)
        return out.reshape(-1, 2).astype(np.float64)

    def _parity_score(self, gray, pts) -> float:
        """Agreement of the grey levels at all (cols+1) x (rows+1) square centres with the expected
        pattern (square (0, 0) black), in [−1, 1]: +1 for a correct order, −1 for the 180°-turned
        order, in between when the detected grid is shifted onto the white margin."""
        gx, gy = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        H, _ = cv2.findHomography(
            np.stack([gx.ravel(), gy.ravel()], 1).astype(np.float64), pts.reshape(-1, 2)
        )
        if H is None:
            return 0.0
        sx, sy = np.meshgrid(np.arange(self.cols + 1) - 0.5, np.arange(self.rows + 1) - 0.5)
        q = cv2.perspectiveTransform(np.stack([sx.ravel(), sy.ravel()], 1)[:, None].astype(np.float64), H)[
            :, 0
        ]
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

    def render(self, px_per_mm: float) -> tuple[UInt8[np.ndarray, "h w"], Float[np.ndarray, "3 3"]]:
        sq = max(8, int(round(self.square_mm * px_per_mm)))
        ppm = sq / self.square_mm
        margin = sq  # a full white square around the grid, as printed boards have
        nx, ny = self.cols + 1, self.rows + 1
        iy, ix = np.mgrid[0 : ny * sq, 0 : nx * sq] // sq
        squares = np.where((ix + iy) % 2 == 0, 0, 255).astype(np.uint8)
        img = np.full((ny * sq + 2 * margin, nx * sq + 2 * margin), 255, np.uint8)
        img[margin : margin + ny * sq, margin : margin + nx * sq] = squares
        return img, scale_matrix(ppm, margin)


def implausible_grid(pts: np.ndarray) -> str:
    """Why a ``[rows, cols, 2]`` corner grid can't be a view of a flat board ("" when it can):
    a fold (cells of both orientations), a non-convex outline, or a jump in the spacing of
    neighbouring corners by more than :data:`MAX_SPACING_RATIO` along a row or a column."""
    a = pts[1:, :-1] - pts[:-1, :-1]  # down
    b = pts[:-1, 1:] - pts[:-1, :-1]  # right
    cross = b[..., 0] * a[..., 1] - b[..., 1] * a[..., 0]
    if pts.shape[0] > 1 and pts.shape[1] > 1 and not (np.all(cross > 0) or np.all(cross < 0)):
        return "folded grid (cells of both orientations)"
    quad = np.array([pts[0, 0], pts[0, -1], pts[-1, -1], pts[-1, 0]])
    e = np.roll(quad, -1, 0) - quad
    turn = e[:, 0] * np.roll(e, -1, 0)[:, 1] - e[:, 1] * np.roll(e, -1, 0)[:, 0]
    if not (np.all(turn > 0) or np.all(turn < 0)):
        return "non-convex outline"
    for axis, name in ((1, "row"), (0, "column")):
        d = np.linalg.norm(np.diff(pts, axis=axis), axis=-1)
        if d.shape[axis] < 2:
            continue
        r = np.diff(np.log(np.maximum(d, 1e-9)), axis=axis)
        worst = float(np.exp(np.abs(r).max()))
        if worst > MAX_SPACING_RATIO:
            return f"uneven spacing along a {name} (neighbouring squares differ {worst:.1f}x)"
    return ""
