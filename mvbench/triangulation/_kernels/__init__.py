"""Compiled kernels (numba) of the whole triangulation: undistortion, DLT, published method, refinement.

One ``prange`` loop over tasks of ``TASK_BLOCKS`` blocks of ``BLOCK`` points (scratch allocated once
per task); inside a block every stage is a loop over the block's points on ``[..., BLOCK]`` scratch
arrays, branch-free where it matters so LLVM vectorises it across points (each point's own
arithmetic keeps the order of a per-point loop): gate → undistort (full OpenCV model: 2 fixed-point
+ 2 Newton steps, scalar fallback where not converged) → per-camera normal equations → (robust) all
pair DLTs → Weiszfeld geometric median → median pair weight per camera → weighted DLT → (refine)
pixel re-weighting rounds → NaN/weights/confidence. One module per stage: ``_undistort`` (gate,
lens), ``_solve`` (normal equations, DLT; ``_eigen`` its exact fallback), ``_pairs``,
``_weiszfeld``, ``_weights``, ``_refine`` (and residuals), ``_output``, ``_driver`` (the
``prange`` loop); ``_common`` the grouped arguments (:class:`KernelRig`, :class:`Options`,
:class:`Outputs`). Everything is float64 except what only feeds the σ = 150 mm pair weights
(the stored pair points, the Weiszfeld iteration, the pair distances and their exp) and the
refinement's pixel weights: float32, twice the SIMD width. ``fastmath=False`` and
``error_model='numpy'`` (IEEE division, no Python exceptions) everywhere but the Weiszfeld sweep. The kernels are cached on disk
(``cache=True``): only the first run on a machine pays the compile (~10–15 s). numba's cache only
notices edits to the file that defines a cached function, so a digest of all these files and
:mod:`mvbench.lens` and :mod:`mvbench._eig4` is checked at import and every kernel is recompiled when
any changed (:mod:`mvbench._numba_cache`).

The DLT is the *homogeneous* one of the lab's code and aniposelib: the smallest eigenvector of the
weighted 4×4 normal matrix of the rows ``w·(x·P₃ − P₁)``, ``w·(y·P₃ − P₂)`` of ``P = [R | t]``
(world mm) acting on ``[X; 1]``. It is solved in the rig's centred, scaled frame
(:func:`mvbench.triangulation._linear.scaled_frame`) as the equivalent generalised problem: each
camera contributes the six unique entries of its 3×3 normal matrix, a 3-vector and ``|b|²``; a set
of cameras is solved by summing them with weights ``w²`` (normalised by the largest weight, so tiny
weights cannot underflow), a closed-form adjugate solve (the inhomogeneous least squares, NaN when
``det / trace³ < 1e-12``: fewer than two cameras, parallel rays) and Newton steps on the secular
equation from there (``_solve.homogeneous``; two more for the block where some point has not
settled, then a scalar fallback); a pair's
point (only an input of the σ = 150 mm weights) by float32 inverse iteration on its correction
instead (``_pairs._pairs_loop_homogeneous``: one step where an a-priori bound on the convergence
ratio says it suffices, four for the points gathered where not, vectorised Newton steps for the
few still unsettled, then the scalar fallback).

Published method, per point: every pair of usable cameras whose two-view system is
regular gives a point; Weiszfeld's geometric median of those points starts at their centroid and
stops after 100 iterations or once a step is < 1e-2 mm (distances floored at 1e-12 scaled units;
steps over-relaxed by ``WEISZFELD_RELAX`` = 1.5, which converges to the same median in ~30 % fewer
iterations); a pair's weight is ``exp(−e²/σ²)`` with ``e`` its distance (mm) from the median; a
camera's weight is the median of its valid pairs' weights (mean of the middle two for an even
count, 0 if none; up to 8 cameras sorted in registers by a comparator network, the ``exp`` a
branch-free float32 polynomial, ``_weights.exp_nonpos``, that vectorises).
"""

from __future__ import annotations

import importlib
from pathlib import Path

from mvbench import _eig4, lens
from mvbench.triangulation._kernels._common import (
    MODE_REFINE as MODE_REFINE,
    MODE_ROBUST as MODE_ROBUST,
    MODE_WEIGHTED as MODE_WEIGHTED,
    KernelRig as KernelRig,
    Options as Options,
    Outputs as Outputs,
)
from mvbench.triangulation._kernels._driver import triangulate_points as triangulate_points
from mvbench._numba_cache import refresh_if_sources_changed

_HERE = Path(__file__).parent
# every stage module (the driver imported them all), checked before any kernel is first called
refresh_if_sources_changed(
    [
        lens,
        _eig4,
        *(
            importlib.import_module(f"{__name__}.{p.stem}")
            for p in sorted(_HERE.glob("_*.py"))
            if p.stem != "__init__"
        ),
    ],
    _HERE / "__pycache__" / "sources.sha256",
)
