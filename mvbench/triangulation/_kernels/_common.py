"""What every kernel stage shares: block sizes, the grouped arguments (numba options: :mod:`mvbench._numba`)."""

from __future__ import annotations

from collections import namedtuple

BLOCK = 128  # points per block: the [.., BLOCK] working arrays of a block stay in cache
TASK_BLOCKS = 2  # blocks per prange task
MODE_WEIGHTED, MODE_ROBUST, MODE_REFINE = 0, 1, 2

# VECTORISE_NOTE: numba lowers ``a if cond else b`` to a branch. LLVM turns it into a vector
# select only where both arms are already computed; an arm that still computes (``x * s + c if ok
# else nan``, even a float conversion) is kept as a branch on some targets and the whole loop stays
# scalar (docs/internals.md, "Why the kernels are written as they are"). So in the loops over points every value is
# computed first and the select only picks between computed values; the results are bit-identical.

KernelRig = namedtuple("KernelRig", "intr dist R ts center scale fov2")
KernelRig.__doc__ = """The rig as the kernels see it (scaled frame, :func:`mvbench.triangulation._linear.scaled_frame`).

``intr [C, 5]`` fx fy cx cy skew; ``dist [C, 8]`` OpenCV k1 k2 p1 p2 k3 k4 k5 k6; ``R [C, 3, 3]``
world → camera; ``ts [C, 3]`` scaled-frame translations; ``center [3]`` mm and ``scale`` mm: world
``X = center + scale · X'``; ``fov2 [C]`` the squared normalised radius ``(x/z)² + (y/z)²`` beyond
which a point is outside what the camera can have seen (:func:`mvbench.triangulation._kernels._output.output_block`;
``inf``: no limit)."""

Options = namedtuple("Options", "gate mode sigma_mm inv_sp2 refine_iters homogeneous")
Options.__doc__ = """What to compute: ``gate`` (confidence), ``mode`` (``MODE_*``), ``sigma_mm``
(published pair weights), ``inv_sp2 [C, 3]`` (1/σ_px², bias x, bias y px per camera, for the
refinement), ``refine_iters`` (0: none), ``homogeneous`` (bool: homogeneous DLT, else inhomogeneous)."""

Outputs = namedtuple("Outputs", "points weights n_cameras confidence residuals undistorted")
Outputs.__doc__ = """The arrays the kernel writes: ``points [N, 3]`` world mm, ``weights [C, N]``,
``n_cameras [N]`` int64, ``confidence [N]``, ``residuals [2, C, N]`` float32 (``[2, C, 0]``: not
computed), ``undistorted [2, C, N]`` (``[2, C, 0]``: neither written nor read)."""
