"""``triangulate``: confidence-weighted DLT and the robust (published + refined) triangulation.

The numerics run in compiled, point-parallel numba kernels (:mod:`mvbench.triangulation._kernels`),
imported on first use so ``import mvbench`` does not load numba; this module validates the input,
builds the rig's scaled frame and reshapes the results.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np
from jaxtyping import Float, Int

from mvbench._settings import resolve
from mvbench.camera import Rig
from mvbench.triangulation._params import METHODS, SIGMA_PX_FLOOR, SIGMA_PX_K, SOLVES, TriangulationParams

_LOCK = threading.Lock()

RAYLEIGH_MEDIAN = 1.1774100225154747  # median |r| / σ for a 2D isotropic Gaussian residual r: √(2 ln 2)


@dataclasses.dataclass
class Triangulation:
    """A triangulated point set.

    Attributes:
        points: ``[*S, 3]`` float64 world points, mm; NaN where fewer than 2 cameras were usable, the
            system was singular or the point lies behind a camera that weighs in its solve.
        weights: ``[C, *S]`` final per-camera weights (0 for unusable detections).
        confidence: ``[*S]`` 3D confidence Σw²/Σw over cameras (NaN where the point is NaN).
        n_cameras: ``[*S]`` int, number of usable detections (finite and kept by the gate).
        n_failed: number of NaN points.
        sigma_px: ``[C]`` the pixel scale of each camera used by the refinement (None without).
    """

    points: Float[np.ndarray, "*batch 3"]
    weights: Float[np.ndarray, "cams *batch"]  # noqa: F821 (a jaxtyping shape)
    confidence: Float[np.ndarray, "*batch"]
    n_cameras: Int[np.ndarray, "*batch"]
    n_failed: int
    sigma_px: Float[np.ndarray, " cams"] | None = None


def _as_points(rig, keypoints) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=np.float64)
    C = len(rig)
    if kp.ndim < 2 or kp.shape[0] != C or kp.shape[-1] != 3:
        raise ValueError(f"keypoints must be [C={C}, ..., 3], got {kp.shape}")
    return kp


def _pinhole_view(rig, kp: np.ndarray):
    """``(rig, kp)`` with every fisheye camera replaced by its distortion-free view and its
    detections undistorted onto it (:meth:`mvbench.camera.Rig.undistort_pixels`): the kernels know
    the pinhole lens model only. Pinhole cameras pass through unchanged; for fisheye cameras the
    refinement's pixel residuals are then measured in the undistorted image."""
    fish = rig.fisheye
    if not fish.any():
        return rig, kp
    kp = np.array(kp, dtype=np.float64)
    for i in np.flatnonzero(fish):
        kp[i, ..., :2] = rig.cameras[i].undistort_pixels(kp[i, ..., :2])
    return _pinhole_rig(rig), kp


def _pinhole_rig(rig):
    """``rig`` with every fisheye camera replaced by its distortion-free view (the rig itself when
    it has none)."""
    if not rig.fisheye.any():
        return rig
    from mvbench.camera import Rig

    return Rig([c.pinhole() if c.fisheye else c for c in rig.cameras], rig.metadata)


_KERNEL_RIGS: dict[
    bytes, object
] = {}  # the kernels' view of a rig, by its cameras' bytes (a few rigs at a time)
_KERNEL_RIGS_MAX = 8


def _kernel_rig(rig):
    """The :class:`KernelRig` of a rig (scaled frame, stacked intrinsics, padded distortion, each
    fisheye camera as its pinhole view as in :func:`_pinhole_view`, the field-of-view limits of the
    real lenses), cached by the bytes of every camera's ``K, dist, R, t``, image size and lens
    model: building it stacks and pads the cameras' arrays and undistorts their image borders
    (~1 ms for 8 cameras), the key costs ~10 µs, and a camera changed in place gets a new key."""
    from mvbench.triangulation._kernels import KernelRig
    from mvbench.triangulation._linear import scaled_frame

    key = b"".join(
        np.asarray(a, dtype=np.float64).tobytes()
        for c in rig.cameras
        for a in (c.K, c.dist, c.R, c.t, c.size, c.fisheye)
    )
    krig = _KERNEL_RIGS.get(key)
    if krig is None:
        fov2 = np.array([_field_of_view2(c) for c in rig.cameras])  # of the real lenses
        rig = _pinhole_rig(rig)
        C = len(rig)
        R, t = rig.R.reshape(C, 3, 3), rig.t.reshape(C, 3)
        center, scale, ts = scaled_frame(R, t)
        K = rig.K.reshape(C, 3, 3)
        intr = np.ascontiguousarray(
            np.stack([K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 0, 1]], -1)
        )
        krig = KernelRig(
            intr,
            np.ascontiguousarray(rig.dist.reshape(C, 8)),
            np.ascontiguousarray(R),
            np.ascontiguousarray(ts),
            np.ascontiguousarray(center, dtype=np.float64),
            float(scale),
            fov2,
        )
        with _LOCK:  # (its arrays are shared by every later call with this rig: never written)
            if len(_KERNEL_RIGS) >= _KERNEL_RIGS_MAX:
                _KERNEL_RIGS.pop(next(iter(_KERNEL_RIGS)))
            _KERNEL_RIGS[key] = krig
    return krig


def _field_of_view2(cam) -> float:
    """``(FOV_FACTOR · r)²`` with ``r`` the largest normalised radius ``√((x/z)² + (y/z)²)`` of the
    camera's image border undistorted (32 points around it; ``inf`` where none undistorts): the
    kernels' output stage fails a point farther off-axis than that in a camera that weighs in."""
    from mvbench.triangulation._kernels._output import FOV_FACTOR

    w, h = cam.size
    s = np.linspace(0.0, 1.0, 9)[:-1]
    border = np.concatenate(
        [
            np.stack([s * w, 0 * s], -1),
            np.stack([w + 0 * s, s * h], -1),
            np.stack([w - s * w, h + 0 * s], -1),
            np.stack([0 * s, h - s * h], -1),
        ]
    )
    with np.errstate(all="ignore"):
        r2 = np.sum(cam.undistort(border) ** 2, axis=-1)
    r2 = r2[np.isfinite(r2)]
    return float(FOV_FACTOR**2 * r2.max()) if r2.size else float("inf")


def _prepare(rig, kp: np.ndarray):
    """What every kernel call on ``kp [C, *S, 3]`` needs, computed once (the adaptive refinement's
    two passes share it): ``(rig, kp [C, N, 3], S, KernelRig)`` with fisheye cameras
    replaced by their pinhole views (:func:`_pinhole_view`)."""
    krig = _kernel_rig(rig)
    rig, kp = _pinhole_view(rig, kp)
    C, S = len(rig), kp.shape[1:-1]
    kp = np.ascontiguousarray(kp.reshape(C, -1, 3))
    return rig, kp, S, krig


@dataclasses.dataclass(frozen=True)
class _Pass:
    """The settings of one kernel pass of :func:`_run`.

    Attributes:
        gate: detections with a lower confidence are unusable.
        robust: the published method (or, with :attr:`_Start.X_init`, its refinement only); else
            the weighted DLT.
        sigma_mm: σ of the published pair weighting, mm.
        sigma_px: the refinement's pixel scale, px: a scalar or ``[C]``.
        refine_iters: pixel-refinement rounds (0: none).
        solve: ``homogeneous`` or ``inhomogeneous`` DLT.
    """

    gate: float
    robust: bool
    sigma_mm: float = TriangulationParams.sigma_mm
    sigma_px: float | np.ndarray = 10.0
    refine_iters: int = 0
    solve: str = TriangulationParams.solve


@dataclasses.dataclass(frozen=True)
class _Start:
    """What a kernel pass of :func:`_run` takes over from the caller or an earlier pass.

    Attributes:
        prep: :func:`_prepare` of ``(rig, kp)`` when the caller has it.
        X_init: ``[*S, 3]`` world mm: refine from these points (only the refinement runs; None:
            solve from the detections).
        bias_px: ``[C, 2]`` each camera's residual bias (detection − projection) that the
            refinement's pixel errors are measured from (None: 0).
        und, res: the undistorted detections and the signed residuals ``[2, C, N]`` of ``X_init``'s
            pass (``residuals=True``), given back so the refinement skips the gate, the
            undistortion and its first round's reprojection.
    """

    prep: tuple | None = None
    X_init: np.ndarray | None = None
    bias_px: np.ndarray | None = None
    und: np.ndarray | None = None
    res: np.ndarray | None = None


def _run(
    rig,
    kp: np.ndarray,
    settings: _Pass,
    wts: np.ndarray | None = None,
    start: _Start = _Start(),
    residuals: bool = False,
):
    """Run the compiled kernel on ``kp [C, *S, 3]`` and assemble the :class:`Triangulation`.

    A detection is usable where its coordinates and confidence (channel 2) are finite, the
    confidence is ≥ ``settings.gate`` and its undistortion is finite. ``wts [C, *S]``: the weights
    of the weighted DLT when not ``settings.robust`` (None: the confidences), or the starting
    weights with ``start.X_init``: then only the refinement runs, from those points.
    ``residuals``: also return the signed residuals ``[2, C, N]`` float32 of the points (NaN where a
    detection is unusable) and the undistorted detections ``[2, C, N]``, as
    ``(Triangulation, residuals, undistorted)`` (for a later pass's :class:`_Start`).
    """
    import numba

    from mvbench.triangulation._kernels import (
        MODE_REFINE,
        MODE_ROBUST,
        MODE_WEIGHTED,
        Options,
        Outputs,
        triangulate_points,
    )

    robust, X_init, bias_px, res, und = settings.robust, start.X_init, start.bias_px, start.res, start.und
    rig, kp, S, krig = _prepare(rig, kp) if start.prep is None else start.prep
    C, N = kp.shape[0], kp.shape[1]
    # every element is written by the kernel (NaN / 0 where a point fails), so no fill here
    pts = np.empty((N, 3))
    w = np.empty((C, N))
    n_cam = np.empty(N, dtype=np.int64)
    conf3 = np.empty(N)
    if res is None:  # written whole by the kernel where asked for
        res = np.empty((2, C, N if residuals else 0), dtype=np.float32)
    if und is None:
        und = np.empty((2, C, N if residuals else 0))
    if N and C:
        if (robust and X_init is None) or wts is None:
            wts = np.empty((C, 0))  # robust: unused; weighted DLT: the confidences kp[..., 2]
        else:
            wts = np.ascontiguousarray(wts, dtype=np.float64).reshape(C, N)
        mode = MODE_WEIGHTED if not robust else (MODE_ROBUST if X_init is None else MODE_REFINE)
        X0 = (
            np.empty((0, 3))
            if X_init is None
            else np.ascontiguousarray(X_init, dtype=np.float64).reshape(N, 3)
        )
        inv_sp2 = np.zeros((C, 3))
        inv_sp2[:, 0] = 1.0 / np.broadcast_to(np.asarray(settings.sigma_px, dtype=np.float64), (C,)) ** 2
        if bias_px is not None:
            inv_sp2[:, 1:] = bias_px
        opts = Options(
            float(settings.gate),
            int(mode),
            float(settings.sigma_mm),
            np.ascontiguousarray(inv_sp2),
            int(settings.refine_iters),
            settings.solve == "homogeneous",
        )
        # one parallel kernel at a time per process (numba's thread pool is shared); tasks are
        # handed out two at a time (dynamic), so a thread descheduled on a busy machine does not
        # hold back the others as static partitioning would
        with _LOCK, numba.parallel_chunksize(2):
            triangulate_points(kp, wts, X0, krig, opts, Outputs(pts, w, n_cam, conf3, res, und))
    else:
        pts[:] = np.nan
        w[:] = 0.0
        n_cam[:] = 0
        conf3[:] = np.nan
    tri = Triangulation(
        points=pts.reshape(S + (3,)),
        weights=w.reshape((C,) + S),
        confidence=conf3.reshape(S),
        n_cameras=n_cam.reshape(S),
        n_failed=int(np.count_nonzero(np.isnan(pts[:, 0]))),
    )
    return (tri, res, und) if residuals else tri


def describe_method(
    method: str = TriangulationParams.method,
    refine: bool = TriangulationParams.refine,
    sigma_mm: float = TriangulationParams.sigma_mm,
    conf_gate: float = TriangulationParams.conf_gate,
    sigma_px: float | None = TriangulationParams.sigma_px,
    refine_iters: int = TriangulationParams.refine_iters,
    solve: str = TriangulationParams.solve,
) -> str:
    """:meth:`TriangulationParams.describe` of these settings.

    >>> describe_method()
    'robust published (σ 150 mm, gate 0.5, homogeneous DLT)'
    """
    return TriangulationParams(method, sigma_mm, conf_gate, refine, sigma_px, refine_iters, solve).describe()


def adaptive_sigma_px(
    rig: Rig,
    keypoints: Float[np.ndarray, "cams *batch 3"],
    points: Float[np.ndarray, "*batch 3"],
    conf_gate: float = TriangulationParams.conf_gate,
    k: float = SIGMA_PX_K,
    floor_px: float = SIGMA_PX_FLOOR,
) -> tuple[Float[np.ndarray, " cams"], Float[np.ndarray, "cams 2"]]:
    """Each camera's pixel scale and bias for the refinement, from the data.

    Camera ``c``'s bias ``b_c`` is the median signed residual ``r = detection − projection`` (px,
    full distortion model) of ``points`` over its gated detections whose point is finite; its scale
    is ``max(floor, k·σ̂_c)`` with ``σ̂_c = median |r − b_c| / √(2 ln 2)`` (the per-axis σ of an
    isotropic 2D Gaussian with that median distance). The refinement weighs ``|r − b_c|``, so a
    camera whose residuals are uniformly biased (a calibration that disagrees by 10–20 px) is
    treated like the others — neither an outlier nor up-weighted — while a detection far from its
    camera's typical residual (a gross outlier) still is. A camera with no residual gets the floor
    and no bias.

    Args:
        rig: :class:`mvbench.Rig`.
        keypoints: ``[C, *S, 3]``.
        points: ``[*S, 3]`` world mm (NaN: not triangulated).
        conf_gate, k, floor_px: the gate, the multiplier and the floor (px).

    Returns:
        ``(sigma_px [C], bias_px [C, 2])``.
    """
    kp = _as_points(rig, keypoints)
    C = len(rig)
    with np.errstate(all="ignore"):
        r = kp[..., :2].reshape(C, -1, 2) - rig.project(np.asarray(points, dtype=np.float64)).reshape(
            C, -1, 2
        )
    conf = kp[..., 2].reshape(C, -1)
    use = np.isfinite(r).all(-1) & np.isfinite(conf) & (conf >= conf_gate)
    r = np.where(use[..., None], r, np.nan)
    return _scale_from_residuals(r[..., 0], r[..., 1], k, floor_px)


def _median(v: np.ndarray, n: int, f=float) -> float:
    """``f`` of the median of the ``n`` non-NaN entries of the 1-D array ``v`` (NaN sort last in
    ``np.partition``, so no gather), by one ``np.partition`` at the upper middle (the lower middle
    of an even count is the largest entry below it): ~6× faster than ``np.median``, which
    partitions at both middles and checks for NaN, and a two-index ``kth`` is ~8× slower than one.
    ``f`` (monotone) is applied to the order statistics before an even count's mean."""
    h = n // 2
    p = np.partition(v, h)
    return f(p[h]) if n % 2 else 0.5 * (f(p[:h].max()) + f(p[h]))


def _sqrt(q) -> float:
    return float(np.sqrt(q))


def _scale_from_residuals(rx: np.ndarray, ry: np.ndarray, k: float, floor_px: float):
    """:func:`adaptive_sigma_px` from signed residuals ``rx, ry [C, N]`` (float32 or float64; NaN:
    not used). The bias medians are taken in the residuals' own dtype (exact: the order
    statistics are the same values), the distances in float64, and the median distance as the
    square root of the median squared distance (``√`` is monotone: the same order statistics, so
    the same value, one square root pass fewer)."""
    C = rx.shape[0]
    sig = np.full(C, float(floor_px))
    bias = np.zeros((C, 2))
    use = np.isfinite(rx) & np.isfinite(ry)
    n_use = use.sum(axis=1)
    if not use.all():  # one NaN pattern for both coordinates, and no ±inf
        rx, ry = (
            np.where(use, rx, np.nan).astype(rx.dtype, copy=False),
            np.where(use, ry, np.nan).astype(ry.dtype, copy=False),
        )
    for c in range(C):  # C medians (the points are vectorised)
        n = int(n_use[c])
        if n:
            bias[c] = _median(rx[c], n), _median(ry[c], n)
            x, y = rx[c].astype(np.float64), ry[c].astype(np.float64)
            x -= bias[c, 0]
            y -= bias[c, 1]
            x *= x
            y *= y
            x += y  # the squared distances, NaN where unused
            sig[c] = max(float(floor_px), k * _median(x, n, _sqrt) / RAYLEIGH_MEDIAN)
    return sig, bias


def triangulate(
    rig: Rig,
    keypoints: Float[np.ndarray, "cams *batch 3"],
    params: TriangulationParams | None = None,
    *,
    sigma_px_k: float = SIGMA_PX_K,
    sigma_px_floor: float = SIGMA_PX_FLOOR,
    **settings: Any,
) -> Triangulation:
    """Triangulate 2D keypoints across a rig.

    Detections are undistorted with each camera's full OpenCV model first. A detection is
    *usable* when its coordinates and confidence are finite and its confidence is ≥ ``conf_gate``.
    Every DLT here is, by default, the *homogeneous* DLT as the lab's code and aniposelib solve it:
    the rows ``w·(x·P₃ − P₁)``, ``w·(y·P₃ − P₂)`` of ``P = [R | t]`` (world mm, normalised image
    coordinates) acting on ``[X; 1]``, the point being the smallest singular vector of that
    system (solved per point in closed form plus Newton steps by compiled kernels,
    :mod:`mvbench.triangulation._kernels`, numba, parallel over points). ``solve="inhomogeneous"``
    solves the same rows as ordinary least squares in ``X`` instead (~5–10 % faster; identical on
    consistent data, ~1 mm apart on real detections that disagree by 10–20 px).

    Methods:
        ``"dlt"``: weighted DLT over the usable detections with weight = confidence (rows scaled by
        the confidence); detections below the gate are removed, not down-weighted.
        ``"robust"``: the published method (default) — confidences binarised at the gate, every
        camera pair triangulated, Weiszfeld geometric median of the pair points (≤ 100 iterations,
        1e-2 mm), per-camera weight = median over its pairs of ``exp(−e²/σ²)`` (``e`` mm from the
        median, σ = ``sigma_mm``), final weighted DLT. With ``refine=True`` (opt-in) the detections
        are then re-weighted ``refine_iters`` times by ``exp(−e_px²/σ_c²)`` of their reprojection
        error in pixels (through the full distortion model), measured from the camera's own
        residual bias, and re-solved; ``σ_c`` and the bias are estimated per camera from the
        published solution's residuals (:func:`adaptive_sigma_px`) unless ``sigma_px`` fixes the
        scale for every camera (then without bias: the plain reprojection error).

    Args:
        rig: :class:`mvbench.Rig`; camera ``c`` of ``keypoints`` is ``rig.cameras[c]``.
        keypoints: ``[C, *S, 3]`` x px, y px, confidence (e.g. ``[C, T, J, 3]`` or ``[C, N, 3]``);
            NaN coordinates or confidence 0 mark a missing detection.
        params: the method and its settings (:class:`TriangulationParams`; None: its defaults, the
            published method).
        sigma_px_k, sigma_px_floor: the adaptive pixel scale's multiplier and floor (px).
        **settings: fields of :class:`TriangulationParams` that replace those of ``params``
            (``method="dlt"``, ``refine=True``, ``conf_gate=0.3``, ...).

    Returns:
        :class:`Triangulation`; points with fewer than 2 usable cameras (or a singular system) are
        NaN and counted in ``n_failed`` — never an exception.

    Example:
        ``triangulate(rig, kp)`` (published), ``triangulate(rig, kp, method="dlt")`` and
        ``triangulate(rig, kp, TriangulationParams(method="dlt"))`` (the same).
    """
    params = resolve(TriangulationParams, params, settings, hint="the method is a keyword: method=...")
    method, conf_gate, sigma_mm, solve = params.method, params.conf_gate, params.sigma_mm, params.solve
    refine, sigma_px, refine_iters = params.refine, params.sigma_px, params.refine_iters
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if solve not in SOLVES:
        raise ValueError(f"solve must be one of {SOLVES}, got {solve!r}")
    kp = _as_points(rig, keypoints)
    if method == "dlt":
        return _run(rig, kp, _Pass(conf_gate, robust=False, solve=solve))
    published = _Pass(conf_gate, robust=True, sigma_mm=sigma_mm, solve=solve)
    if not refine or refine_iters <= 0:
        return _run(rig, kp, published)
    if sigma_px is not None:
        tri = _run(rig, kp, dataclasses.replace(published, sigma_px=sigma_px, refine_iters=refine_iters))
        tri.sigma_px = np.full(len(rig), float(sigma_px))
        return tri
    prep = _prepare(rig, kp)
    pub, res, und = _run(rig, kp, published, start=_Start(prep), residuals=True)
    sig, bias = _scale_from_residuals(res[0], res[1], sigma_px_k, sigma_px_floor)
    tri = _run(
        rig,
        kp,
        dataclasses.replace(published, sigma_px=sig, refine_iters=refine_iters),
        wts=pub.weights,
        start=_Start(prep, X_init=pub.points, bias_px=bias, und=und, res=res),
    )
    tri.sigma_px = sig
    return tri
