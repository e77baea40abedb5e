"""Bundle adjustment of all cameras and board poses: ``scipy.optimize.least_squares`` (trf) with a
sparse Jacobian pattern, a robust loss and ``x_scale='jac'``.

Parameters: per camera a Rodrigues rotation and translation (camera 0 held fixed: it sets the
gauge; the board's known size sets the scale) and, by default, the intrinsics ``fx fy cx cy`` and
every distortion term of the chosen model (:data:`calib.intrinsics.MODELS`: up to k1–k6 with
tangential terms, or the 4 fisheye terms) — refining intrinsics jointly uses every view of every
camera, not just the subset each ``calibrateCamera`` saw. Per frame a board → world pose.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from jaxtyping import Float
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from threadpoolctl import threadpool_limits

from mvbench._settings import resolve
from calib.intrinsics import MODELS, cells_covered
from mvbench.lens import distort_fisheye, distort_normalized, to_pixels
from mvbench.rotations import matrix_to_rotvec, rotvec_to_matrix


MAX_FRAMES = (
    100  # board frames in the bundle adjustment (its cost grows with the corners; its accuracy does not)
)
VIEWS_PER_CAMERA = 20  # every camera keeps at least this many of its views (all when it has fewer)


def select_frames(
    corners: Float[np.ndarray, "C F N 2"],
    sizes: list[tuple[int, int]],
    max_frames: int = MAX_FRAMES,
    keep: int | None = None,
) -> np.ndarray:
    """At most ``max_frames`` board frames for the bundle adjustment, chosen greedily: each next
    frame adds the most image cells not yet covered, over all cameras, plus credit for cameras that
    have fewer than :data:`VIEWS_PER_CAMERA` views so far; the rest, when the coverage is complete,
    spread evenly. ``keep`` (a frame that must be in, e.g. the world's) goes first. Returns sorted
    indices into F (all when there are no more than ``max_frames``)."""
    C, F = corners.shape[:2]
    if F <= max_frames:
        return np.arange(F)
    cells = np.stack([cells_covered(corners[c], sizes[c]) for c in range(C)])  # [C, F, G]
    seen = np.isfinite(corners[..., 0]).any(-1)  # [C, F]
    quota = np.minimum(seen.sum(1), VIEWS_PER_CAMERA)
    covered = np.zeros((C, cells.shape[2]), bool)
    views = np.zeros(C, int)
    chosen: list[int] = []
    free = np.ones(F, bool)
    if keep is not None:
        chosen.append(int(keep))
        free[keep] = False
        covered |= cells[:, keep]
        views += seen[:, keep]
    while len(chosen) < max_frames:
        new = (cells & ~covered[:, None]).sum(2)  # [C, F]
        need = seen & (views < quota)[:, None]
        gain = np.where(free, new.sum(0) + 3.0 * need.sum(0) + 1e-3 * seen.sum(0), -1.0)
        k = int(np.argmax(gain))
        if gain[k] < 1:
            break
        chosen.append(k)
        free[k] = False
        covered |= cells[:, k]
        views += seen[:, k]
    rest = np.where(free)[0]
    n_more = max_frames - len(chosen)
    if n_more > 0 and len(rest):
        chosen.extend(rest[np.unique(np.linspace(0, len(rest) - 1, n_more).round().astype(int))].tolist())
    return np.sort(np.array(chosen[:max_frames]))


@dataclasses.dataclass(frozen=True)
class BundleParams:
    """How :func:`bundle_adjust` solves.

    Attributes:
        fit_intrinsics: refine ``fx fy cx cy`` and the model's distortion terms too; else hold
            the start's ``K``, ``dist``.
        loss: ``least_squares`` robust loss (``soft_l1``, ``huber``, ``cauchy``, ``linear``).
        f_scale_px: where the robust loss bends, px.
        outlier_px: after a pass, observations with a residual above this are dropped and the
            problem solved again (up to 3 passes, until the inlier set stops changing).
        max_nfev: function evaluations per pass.
        model: distortion model (a key of :data:`calib.intrinsics.MODELS`); every one of its
            terms is refined, the others held at 0.
    """

    fit_intrinsics: bool = True
    loss: str = "soft_l1"
    f_scale_px: float = 1.0
    outlier_px: float = 4.0
    max_nfev: int = 200
    model: str = "k3"


@dataclasses.dataclass
class RigEstimate:
    """Cameras and board poses: what :func:`bundle_adjust` starts from (and, as its
    :class:`BundleResult`, returns refined).

    Attributes:
        K: ``[C, 3, 3]``. dist: ``[C, 4|5|8]`` (the model's length). R, t: ``[C, 3, 3]``, ``[C, 3]`` world → camera.
        board_rvec, board_t: ``[F, 3]`` board → world per frame.
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    board_rvec: np.ndarray
    board_t: np.ndarray


@dataclasses.dataclass
class BundleResult(RigEstimate):
    """Refined rig parameters (:class:`RigEstimate`'s) and residuals.

    Attributes:
        residuals_px: ``[M, 2]`` final reprojection residuals. cam_index: ``[M]`` their camera.
        inlier: ``[M]`` residuals under the outlier cut of the final pass.
        rms_px: RMS over inliers (norm of the 2-vector). success, message: optimiser status.
    """

    residuals_px: np.ndarray
    cam_index: np.ndarray
    inlier: np.ndarray
    rms_px: float
    success: bool
    message: str
    frame_index: np.ndarray | None = None  # [M] the board frame (position in the F axis) of each residual
    observed_px: np.ndarray | None = None  # [M, 2] the detections the residuals belong to


def _observations(corners: np.ndarray):
    """``[C, F, N, 2]`` → (cam, frame, corner) index arrays and ``[M, 2]`` pixels of finite corners."""
    c, f, n = np.nonzero(np.isfinite(corners[..., 0]))
    return c, f, n, corners[c, f, n]


class _Layout:
    """Parameter vector layout: ``[intrinsics C x (4 + free terms) (if fitted) | poses of cameras
    1.. (C-1) x 6 | board poses F x 6]``; camera 0's pose is fixed at the identity (the gauge)."""

    def __init__(self, C, F, fit_intr, n_intr_per_camera):
        self.C, self.F, self.fit = C, F, fit_intr
        self.k = n_intr_per_camera
        self.n_intr = C * self.k if fit_intr else 0
        self.n_pose = (C - 1) * 6
        self.size = self.n_intr + self.n_pose + F * 6

    def pack(self, intr, cam_pose, board_pose):
        parts = [intr.ravel()] if self.fit else []
        return np.concatenate(parts + [cam_pose[1:].ravel(), board_pose.ravel()])

    def unpack(self, x):
        intr = x[: self.n_intr].reshape(self.C, self.k) if self.fit else None
        cam_pose = np.concatenate(
            [np.zeros((1, 6)), x[self.n_intr : self.n_intr + self.n_pose].reshape(-1, 6)]
        )
        board_pose = x[self.n_intr + self.n_pose :].reshape(self.F, 6)
        return intr, cam_pose, board_pose

    def sparsity(self, cam, frame):
        """``[2M, size]`` 0/1 pattern: a corner's residuals touch its camera's and frame's blocks."""
        M = len(cam)
        blocks = []
        if self.fit:
            blocks.append(cam[:, None] * self.k + np.arange(self.k))
        blocks.append(np.where(cam[:, None] > 0, self.n_intr + (cam[:, None] - 1) * 6 + np.arange(6), -1))
        blocks.append(self.n_intr + self.n_pose + frame[:, None] * 6 + np.arange(6))
        cols = np.repeat(np.concatenate(blocks, 1), 2, axis=0)
        rows = np.repeat(np.arange(2 * M), cols.shape[1])
        flat = cols.ravel()
        m = flat >= 0
        return coo_matrix((np.ones(m.sum()), (rows[m], flat[m])), shape=(2 * M, self.size)).tocsr()


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What the parameter vector does not carry: its layout, the board points ``obj [N, 3]``, the
    held intrinsics ``K0 [C, 3, 3]`` and distortion ``d0 [C, 8|4]``, the indices ``free`` of the
    distortion terms that ``x`` carries, and whether the model is the fisheye one."""

    lay: _Layout
    obj: np.ndarray
    K0: np.ndarray
    d0: np.ndarray
    free: tuple[int, ...]
    fisheye: bool


def _project(x, prob: _Problem, cam, frame, corner):
    """Pixels ``[M, 2]`` of the observed corners (``cam``, ``frame``, ``corner``: ``[M]`` indices)
    under parameters ``x``."""
    obj, K0, d0, free = prob.obj, prob.K0, prob.d0, prob.free
    intr, cam_pose, board_pose = prob.lay.unpack(x)
    Rc = rotvec_to_matrix(cam_pose[:, :3])
    Rf = rotvec_to_matrix(board_pose[:, :3])
    Xw = np.einsum("mij,mj->mi", Rf[frame], obj[corner]) + board_pose[frame, 3:]
    Xc = np.einsum("mij,mj->mi", Rc[cam], Xw) + cam_pose[cam, 3:]
    xy = Xc[:, :2] / Xc[:, 2:3]
    if intr is not None:
        fx, fy, cx, cy = (intr[cam, i] for i in range(4))
        dc = d0.copy()
        dc[:, list(free)] = intr[:, 4:]
        d = dc[cam]
    else:
        fx, fy, cx, cy = K0[cam, 0, 0], K0[cam, 1, 1], K0[cam, 0, 2], K0[cam, 1, 2]
        d = d0[cam]
    xyd = distort_fisheye(xy, d) if prob.fisheye else distort_normalized(xy, d)
    return np.stack(to_pixels(xyd[:, 0], xyd[:, 1], fx, fy, cx, cy, 0.0), -1)  # skew is not fitted


def bundle_adjust(
    obj: Float[np.ndarray, "N 3"],
    corners: Float[np.ndarray, "C F N 2"],
    start: RigEstimate,
    params: BundleParams | None = None,
    **settings: Any,
) -> BundleResult:
    """Refine cameras (and intrinsics) and board poses jointly.

    Args:
        obj: ``[N, 3]`` board points, mm.
        corners: ``[C, F, N, 2]`` detections, px (NaN = missing).
        start: the initial cameras and board poses (:class:`RigEstimate`, e.g. an earlier
            :class:`BundleResult`): ``K``, ``dist`` ``[C, 3, 3]``, ``[C, 4|5|8]`` (skew is dropped
            when fitting); ``R``, ``t`` ``[C, 3, 3]``, ``[C, 3]`` world → camera, camera 0 the
            identity (the world is camera 0's frame during the adjustment); ``board_rvec``,
            ``board_t`` ``[F, 3]`` board → world.
        params: the solver's settings (:class:`BundleParams`; None: its defaults).
        **settings: fields of :class:`BundleParams` that replace those of ``params``
            (``fit_intrinsics=False``, ``model="k1k2"``, ...).

    Returns:
        :class:`BundleResult`.
    """
    params = resolve(BundleParams, params, settings)
    model = params.model
    C, F = corners.shape[:2]
    cam, frame, corner, uv = _observations(corners)
    K0 = np.asarray(start.K, np.float64)
    _, free, n_dist = MODELS[model]
    fisheye = model == "fisheye"
    d0 = np.zeros((C, 4 if fisheye else 8))
    d0[:, : np.asarray(start.dist).shape[1]] = start.dist
    lay = _Layout(C, F, params.fit_intrinsics, 4 + len(free))
    prob = _Problem(lay, obj, K0, d0, tuple(free), fisheye)
    intr0 = np.concatenate([K0[:, 0, 0:1], K0[:, 1, 1:2], K0[:, 0, 2:3], K0[:, 1, 2:3], d0[:, list(free)]], 1)
    x = lay.pack(
        intr0,
        np.concatenate([matrix_to_rotvec(start.R), start.t], 1),
        np.concatenate([start.board_rvec, start.board_t], 1),
    )

    keep = np.ones(len(cam), bool)
    result = None
    for _pass in range(3):
        c_, f_, n_, uv_ = cam[keep], frame[keep], corner[keep], uv[keep]

        def fun(x):
            return (_project(x, prob, c_, f_, n_) - uv_).ravel()

        # lsmr does thousands of dot products on long vectors: a multi-threaded BLAS spends far
        # more time synchronising its threads than computing them (5x slower on a busy 2-core box)
        with threadpool_limits(1, user_api="blas"):
            result = least_squares(
                fun,
                x,
                jac_sparsity=lay.sparsity(c_, f_),
                loss=params.loss,
                f_scale=params.f_scale_px,
                x_scale="jac",
                method="trf",
                tr_options={"atol": 1e-8, "btol": 1e-8},
                max_nfev=params.max_nfev,
                xtol=1e-8,
                ftol=1e-9,
            )
        x = result.x
        res = _project(x, prob, cam, frame, corner) - uv
        new_keep = np.linalg.norm(res, axis=1) < params.outlier_px
        if np.array_equal(new_keep, keep) or not new_keep.any():
            break
        keep = new_keep

    intr, cam_pose, board_pose = lay.unpack(x)
    Kout, dout = K0.copy(), d0.copy()
    if intr is not None:
        Kout[:, 0, 0], Kout[:, 1, 1], Kout[:, 0, 2], Kout[:, 1, 2] = (
            intr[:, 0],
            intr[:, 1],
            intr[:, 2],
            intr[:, 3],
        )
        Kout[:, 0, 1] = 0.0
        dout[:, list(free)] = intr[:, 4:]
    dout = dout[:, :n_dist]
    inl = new_keep  # `res` and `new_keep` are the final x's, computed on every way out of the loop
    rms = float(np.sqrt(np.mean(np.sum(res[inl] ** 2, 1)))) if inl.any() else float("nan")
    return BundleResult(
        Kout,
        dout,
        rotvec_to_matrix(cam_pose[:, :3]),
        cam_pose[:, 3:],
        board_pose[:, :3],
        board_pose[:, 3:],
        res,
        cam,
        inl,
        rms,
        bool(result.success),
        str(result.message),
        frame,
        uv,
    )
