"""Synthetic board videos rendered through a known rig (for tests, ``mvbench synth`` and the demo).

World: z up, the mat is the plane z = 0 around the origin (mm). The board moves smoothly over the
mat, printed face up, tilted up to ``max_tilt_deg`` and lifted 0–400 mm. Each frame is rendered
exactly: every *distorted* output pixel is undistorted with the camera's full model
(:meth:`mvbench.Camera.undistort`, once per camera), intersected with the board plane through the
plane → camera homography, and sampled from a high-resolution drawing of the board
(``cv2.remap``); then blur and Gaussian grey-level noise are added.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import concurrent.futures as cf
import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np
from jaxtyping import Float
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from calib.boards import Board, parse_board
from mvbench.camera import Camera, Rig
from mvbench.synth.rig import look_at

BACKGROUND = 110  # grey level of the mat
BACK_CONTRAST = 0.6  # the print's contrast seen through the sheet, from behind


@dataclasses.dataclass(frozen=True)
class BoardRendering:
    """What :func:`render_board_videos` films: the board's motion and how the images look.

    Attributes:
        n_frames: frames per camera; frame i shows the same board pose in every camera.
        noise_sigma: grey-level noise standard deviation (0–255 scale).
        blur: apply a σ = 0.8 px Gaussian blur.
        inverted: the board printed inverted (white markers and squares on black).
        trajectory: keyword arguments of :func:`board_trajectory` (``extent_mm``, ``height_mm``,
            ``max_tilt_deg``; empty: its defaults).

    :func:`render_board_images` takes the same settings as keywords (40 frames by default).
    """

    n_frames: int = 120
    noise_sigma: float = 2.0
    blur: bool = True
    inverted: bool = False
    trajectory: Mapping[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class VideoEncoding:
    """How :func:`render_board_videos` encodes each camera's video (:class:`mvbench.video.VideoWriter`).

    Attributes:
        fps: frame rate (also the time base of :func:`board_trajectory`'s key positions).
        codec: ``"mp4v"`` (OpenCV) or ``"h264"`` (PyAV's libx264).
        bitrate, gop: mp4v's bit/s and frames between key frames (``None``: OpenCV's defaults,
            ~12 Mbit/s at 1920 × 1080, a key frame every 12).
        crf, preset: libx264's quality and speed preset.
    """

    fps: float = 30
    bitrate: int | None = None
    gop: int | None = None
    codec: str = "mp4v"
    crf: int = 20
    preset: str = "veryfast"


@dataclasses.dataclass(frozen=True)
class _Scene:
    """What every camera films: the board, its drawing (``S``: board mm → drawing px) and its
    board → world pose ``R_wb [F, 3, 3]``, ``t_wb [F, 3]`` at each frame."""

    board: Board
    drawing: np.ndarray
    S: np.ndarray
    R_wb: np.ndarray
    t_wb: np.ndarray


@dataclasses.dataclass(frozen=True)
class RingLayout:
    """Where :func:`ring_rig`'s cameras stand and the lens they share, before each camera's jitter.

    Attributes:
        focal_px: focal length; ``None``: ``0.9 * width`` (a ~58° horizontal field of view).
        distance_mm: range of camera distances from the origin.
        elevation_deg: range of elevation angles above the mat.
        dist: base distortion (k1 k2 p1 p2 k3); each camera gets a jittered copy.
    """

    focal_px: float | None = None
    distance_mm: tuple[float, float] = (1200.0, 2000.0)
    elevation_deg: tuple[float, float] = (35.0, 65.0)
    dist: Sequence[float] = (-0.12, 0.05, 0.0005, -0.0004, -0.01)


def ring_rig(
    n_cameras: int = 8,
    size: tuple[int, int] = (1920, 1080),
    seed: int = 0,
    roll_deg: Sequence[float] = (),
    below: Sequence[int] = (),
    layout: RingLayout = RingLayout(),
) -> Rig:
    """A ring of cameras around the mat looking at the origin (a rig for synthetic tests).

    Args:
        n_cameras: number of cameras, spread in azimuth with jitter.
        size: image ``(width, height)``.
        seed: random seed.
        roll_deg: per camera, a turn of the camera about its optical axis: ±90 mounts it in portrait
            (its image ``(height, width)``), 180 upside down (missing entries: 0).
        below: indices of cameras placed under the mat, looking up at the board's back (the board's
            print seen through the sheet, mirrored).
        layout: the ranges the cameras' distances and elevations are drawn from, the focal length
            and the base distortion (:class:`RingLayout`).
    """
    rng = np.random.default_rng(seed)
    w, h = size
    f0 = layout.focal_px or 0.9 * w
    cams = []
    for i in range(n_cameras):
        az = 2 * np.pi * i / n_cameras + rng.uniform(-0.2, 0.2)
        el = np.deg2rad(rng.uniform(*layout.elevation_deg)) * (-1 if i in below else 1)
        d = rng.uniform(*layout.distance_mm)
        eye = d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        roll = float(roll_deg[i]) if i < len(roll_deg) else 0.0
        R, t = look_at(eye, rng.normal(0, 40, 3) * [1, 1, 0], roll=np.deg2rad(roll))
        f = f0 * rng.uniform(0.95, 1.05)
        cw, ch = (h, w) if round(roll / 90) % 2 else (w, h)
        K = np.array(
            [
                [f, 0, cw / 2 + rng.uniform(-10, 10)],
                [0, f * rng.uniform(0.998, 1.002), ch / 2 + rng.uniform(-8, 8)],
                [0, 0, 1],
            ]
        )
        dd = np.asarray(layout.dist, np.float64) * rng.uniform(0.8, 1.2, len(layout.dist))
        cams.append(Camera(f"cam{i + 1:02d}", (cw, ch), K, dd, R, t))
    return Rig(cams, {"units": "mm"})


def board_trajectory(
    board: Board,
    n_frames: int,
    seed: int = 0,
    extent_mm: tuple[float, float] = (700.0, 450.0),
    height_mm: tuple[float, float] = (0.0, 400.0),
    max_tilt_deg: float = 45.0,
    fps: float = 30.0,
) -> tuple[Float[np.ndarray, "F 3 3"], Float[np.ndarray, "F 3"]]:
    """Smooth random board poses over the mat.

    Returns:
        ``(R_wb [F, 3, 3], t_wb [F, 3])``: board → world, so ``X_world = R_wb @ X_board + t_wb``
        (mm). The board's centre follows a spline through random key positions (one every ~0.4 s).
    """
    rng = np.random.default_rng(seed)
    n_key = max(4, int(np.ceil(n_frames / (0.4 * fps))) + 2)
    tk = np.linspace(0, n_frames - 1, n_key)
    centre = np.stack(
        [
            rng.uniform(-extent_mm[0], extent_mm[0], n_key),
            rng.uniform(-extent_mm[1], extent_mm[1], n_key),
            rng.uniform(*height_mm, n_key),
        ],
        axis=1,
    )
    # tilt as a 2-vector (axis in the mat plane × angle) so the spline never exceeds max_tilt
    tilt_dir = rng.uniform(0, 2 * np.pi, n_key)
    tilt_amt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform(0, 1, n_key))
    tilt = np.stack([np.cos(tilt_dir) * tilt_amt, np.sin(tilt_dir) * tilt_amt], axis=1)
    yaw = np.cumsum(rng.uniform(-1.2, 1.2, n_key)) + rng.uniform(0, 2 * np.pi)
    tt = np.arange(n_frames)
    c = CubicSpline(tk, centre, bc_type="natural")(tt)
    c[:, 2] = np.clip(c[:, 2], *height_mm)
    tl = CubicSpline(tk, tilt, bc_type="natural")(tt)
    norm = np.linalg.norm(tl, axis=1, keepdims=True)
    tl *= np.minimum(1.0, np.deg2rad(max_tilt_deg) / np.maximum(norm, 1e-12))
    yw = CubicSpline(tk, yaw, bc_type="natural")(tt)
    # board frame has z into the printed face: flip it so the face looks up (+z world)
    face_up = Rotation.from_euler("x", 180, degrees=True)
    rot = (
        Rotation.from_rotvec(np.concatenate([tl, np.zeros((n_frames, 1))], 1))
        * Rotation.from_euler("z", yw[:, None])
        * face_up
    )
    R_wb = rot.as_matrix()
    mid = board.object_points.mean(axis=0)
    t_wb = c - np.einsum("fij,j->fi", R_wb, mid)
    return R_wb, t_wb


class _CameraRenderer:
    """Per-camera precomputation: the undistorted ray of every distorted pixel."""

    def __init__(self, cam: Camera, step: int = 8, noise_sigma: float = 0.0, seed: int = 0):
        self.cam = cam
        self.noise_sigma = noise_sigma
        w, h = cam.size
        # the exact undistortion on a coarse grid (every `step` px), then separable linear
        # interpolation: the map is smooth, so this agrees with undistorting every pixel to
        # ~1e-3 px at a fraction of the cost
        nx, ny = -(-(w - 1) // step) + 1, -(-(h - 1) // step) + 1
        gu, gv = np.meshgrid(np.arange(nx) * float(step), np.arange(ny) * float(step))
        coarse = cam.undistort(np.stack([gu, gv], -1))

        def lerp_index(n, m):
            pos = np.arange(n) / step
            i0 = np.minimum(pos.astype(int), m - 2)
            return i0, (pos - i0)[:, None]

        iy, fy = lerp_index(h, ny)
        ix, fx = lerp_index(w, nx)
        rows = coarse[iy] * (1 - fy[..., None]) + coarse[iy + 1] * fy[..., None]  # [h, nx, 2]
        xy = (rows[:, ix] * (1 - fx) + rows[:, ix + 1] * fx).astype(np.float32)
        self.rays = np.concatenate([xy, np.ones((h, w, 1), np.float32)], -1)  # [H, W, 3]
        # one noise field per camera, cropped at a random offset each frame (fresh noise per frame
        # costs as much as the rest of the rendering; its frame-to-frame correlation is irrelevant)
        self.pad = 64
        self.noise = np.zeros((h + self.pad, w + self.pad), np.float32)
        if noise_sigma > 0:
            cv2.setRNGSeed(int(seed % 2_147_483_647))  # OpenCV's RNG is per thread
            cv2.randn(self.noise, 0.0, float(noise_sigma))

    def render(
        self,
        scene: _Scene,
        f: int,
        rng: np.random.Generator,
        blur: bool,
        back_contrast: float = BACK_CONTRAST,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``f`` of ``scene``: ``(image [H, W] uint8, corners [N, 2] px)`` (NaN: a corner
        outside the image or behind the camera); the noise (``noise_sigma`` > 0) cropped with ``rng``."""
        cam = self.cam
        drawing, S, board = scene.drawing, scene.S, scene.board
        R_wb, t_wb = scene.R_wb[f], scene.t_wb[f]
        w, h = cam.size
        R_cb = cam.R @ R_wb
        t_cb = cam.R @ t_wb + cam.t
        # the board frame's z points into the printed face: a camera on the face's side looks along it
        from_behind = float(R_cb[:, 2] @ t_cb) < 0
        Hn = np.column_stack([R_cb[:, 0], R_cb[:, 1], t_cb])  # board (X, Y, 1) → camera ray
        img = np.full((h, w), BACKGROUND, np.float32)
        # region of interest: the board outline (drawing border) projected with distortion
        dh, dw = drawing.shape
        Sinv = np.linalg.inv(S)
        edge = np.linspace(0, 1, 16)
        border = np.concatenate(
            [
                np.stack([edge * dw, np.zeros(16)], 1),
                np.stack([edge * dw, np.full(16, dh)], 1),
                np.stack([np.zeros(16), edge * dh], 1),
                np.stack([np.full(16, dw), edge * dh], 1),
            ]
        )
        bmm = (Sinv @ np.column_stack([border - 0.5, np.ones(len(border))]).T).T
        pc = (R_cb @ np.column_stack([bmm[:, :2], np.zeros(len(bmm))]).T).T + t_cb
        if np.all(pc[:, 2] > 1):
            px = cam.project(
                np.einsum("ij,nj->ni", R_wb, np.column_stack([bmm[:, :2], np.zeros(len(bmm))])) + t_wb
            )
            x0, y0 = np.floor(np.clip(px.min(0) - 4, 0, [w, h])).astype(int)
            x1, y1 = np.ceil(np.clip(px.max(0) + 4, 0, [w, h])).astype(int)
            if x1 > x0 and y1 > y0:
                rays = self.rays[y0:y1, x0:x1]
                M = (S @ np.linalg.inv(Hn)).astype(np.float32)
                q = rays @ M.T
                valid = q[..., 2] > 0
                with np.errstate(divide="ignore", invalid="ignore"):
                    mx = np.where(valid, q[..., 0] / q[..., 2], -1e4).astype(np.float32)
                    my = np.where(valid, q[..., 1] / q[..., 2], -1e4).astype(np.float32)
                roi = img[y0:y1, x0:x1]
                cv2.remap(drawing, mx, my, cv2.INTER_LINEAR, dst=roi, borderMode=cv2.BORDER_TRANSPARENT)
                if from_behind:  # the print seen through the sheet: mirrored (by the geometry) and dimmer
                    roi -= BACKGROUND
                    roi *= back_contrast
                    roi += BACKGROUND
                if blur:  # the background is flat: blurring the board's box (+ margin) is enough
                    bx0, by0, bx1, by1 = max(x0 - 4, 0), max(y0 - 4, 0), min(x1 + 4, w), min(y1 + 4, h)
                    img[by0:by1, bx0:bx1] = cv2.GaussianBlur(img[by0:by1, bx0:bx1], (0, 0), 0.8)
        world = np.einsum("ij,nj->ni", R_wb, board.object_points) + t_wb
        corners = cam.project(world)
        depth = cam.world_to_camera(world)[:, 2]
        inside = (
            (depth > 0)
            & (corners[:, 0] >= 0)
            & (corners[:, 0] <= w - 1)
            & (corners[:, 1] >= 0)
            & (corners[:, 1] <= h - 1)
        )
        corners[~inside] = np.nan
        if self.noise_sigma > 0:
            oy, ox = rng.integers(0, self.pad, 2)
            img += self.noise[oy : oy + h, ox : ox + w]
        np.clip(img + 0.5, 0, 255, out=img)
        return img.astype(np.uint8), corners


def _drawing(board: Board, rig: Rig, inverted: bool = False):
    """The board drawn at ~2 drawing px per image px at the closest approach, pre-blurred;
    ``inverted``: printed white on black, as some tools print boards."""
    scale = max(c.K[0, 0] / max(np.linalg.norm(c.center) - 600.0, 300.0) for c in rig)
    img, S = board.render(min(2.0 * scale, 4000.0 / max(board.object_points.max(0)[:2].max(), 1.0)))
    if inverted:
        img = 255 - img
    return cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0), S


def _scene(board: Board, rig: Rig, rendering: BoardRendering, seed: int, fps: float | None = None) -> _Scene:
    """The board's trajectory (``fps``: its time base; None: :func:`board_trajectory`'s, or the
    trajectory's own) and drawing for ``rendering``."""
    timing = {} if fps is None else {"fps": fps}
    R_wb, t_wb = board_trajectory(board, rendering.n_frames, seed=seed, **timing, **rendering.trajectory)
    drawing, S = _drawing(board, rig, rendering.inverted)
    return _Scene(board, drawing, S, R_wb, t_wb)


def _render_camera(
    cam: Camera,
    scene: _Scene,
    rendering: BoardRendering,
    seed: int,
    sink: Callable[[int, np.ndarray, np.ndarray], None],
) -> None:
    """Every frame of ``scene`` through ``cam``, each handed to ``sink(frame, image, corners)``."""
    rend = _CameraRenderer(cam, noise_sigma=rendering.noise_sigma, seed=seed)
    rng = np.random.default_rng(seed)
    for f in range(len(scene.R_wb)):
        img, corners = rend.render(scene, f, rng, rendering.blur)
        sink(f, img, corners)


def render_board_images(
    rig: Rig,
    board_spec: str | Board,
    n_frames: int = 40,
    seed: int = 0,
    noise_sigma: float = 2.0,
    blur: bool = True,
    inverted: bool = False,
    **trajectory: Any,
) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Render board frames in memory (no video codec).

    Args:
        rig: the cameras (their ``size`` sets the resolution).
        board_spec: a board spec or :class:`Board`.
        n_frames: frames per camera; frame i shows the same board pose in every camera.
        seed: random seed (trajectory and noise).
        noise_sigma: grey-level noise standard deviation (0–255 scale).
        blur: apply a σ = 0.8 px Gaussian blur.
        inverted: the board printed inverted (white markers and squares on black).
        **trajectory: passed to :func:`board_trajectory`.

    Cameras that see the board's back (e.g. :func:`ring_rig`'s ``below``) see its print mirrored, at
    :data:`BACK_CONTRAST` of its contrast, as through the sheet.

    Returns:
        camera name → list over frames of ``(image [H, W] uint8, corners [N, 2] px)``; ground-truth
        corners outside the image or behind the camera are NaN.
    """
    rendering = BoardRendering(n_frames, noise_sigma, blur, inverted, trajectory)
    scene = _scene(parse_board(board_spec), rig, rendering, seed)
    out = {c.name: [None] * n_frames for c in rig}

    def job(ci, cam):
        def sink(f, img, corners):
            out[cam.name][f] = (img, corners)

        _render_camera(cam, scene, rendering, seed + 7919 * (ci + 1), sink)

    with cf.ThreadPoolExecutor(max_workers=min(len(rig), os.cpu_count() or 1)) as pool:
        list(pool.map(lambda a: job(*a), enumerate(rig)))
    return out


def render_board_videos(
    rig: Rig,
    board_spec: str | Board,
    out_dir: str | os.PathLike,
    rendering: BoardRendering | None = None,
    encoding: VideoEncoding | None = None,
    seed: int = 0,
) -> dict[str, Path]:
    """Render frame-synchronised board videos ``<out_dir>/<camera>.mp4``.

    Args:
        rig, board_spec, seed: as :func:`render_board_images`.
        out_dir: the folder written (made when missing).
        rendering: the frames, the board's motion and the images' noise, blur and print
            (:class:`BoardRendering`; None: its defaults, 120 frames).
        encoding: the encoder (:class:`VideoEncoding`; None: mp4v at OpenCV's defaults, 30 fps).

    Returns:
        camera name → video path.

    Example:
        ``render_board_videos(rig, spec, out, BoardRendering(n_frames=40, trajectory={"max_tilt_deg": 30}),
        VideoEncoding(codec="h264", crf=22), seed=1)``.
    """
    from mvbench.video import VideoWriter

    rendering = BoardRendering() if rendering is None else rendering
    enc = VideoEncoding() if encoding is None else encoding
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scene = _scene(parse_board(board_spec), rig, rendering, seed, fps=enc.fps)
    paths = {c.name: out_dir / f"{c.name}.mp4" for c in rig}

    def job(ci, cam):
        with VideoWriter(
            paths[cam.name],
            enc.fps,
            codec=enc.codec,
            crf=enc.crf,
            preset=enc.preset,
            bitrate=enc.bitrate,
            gop=enc.gop,
        ) as w:
            _render_camera(
                cam, scene, rendering, seed + 7919 * (ci + 1), lambda f, img, corners: w.write(img)
            )

    with cf.ThreadPoolExecutor(max_workers=min(len(rig), os.cpu_count() or 1)) as pool:
        list(pool.map(lambda a: job(*a), enumerate(rig)))
    return paths
