"""The options every numba kernel of mvbench is compiled with, in one place.

``cache=True`` everywhere (where the cache lives: :mod:`mvbench._kernel_cache`; keeping it
consistent with the sources, this file included: :mod:`mvbench._numba_cache`) and ``nogil=True``
(kernels run in threads). The variants differ only where a kernel's results depend on it, so each
keeps the exact flags it is validated with:

- :data:`OPT`: IEEE arithmetic (``fastmath=False``) and numpy's error model (a division by zero
  gives inf / NaN as in numpy, no Python exception); :data:`INLINE` the same, inlined by numba
  (constant flags then compile away).
- :data:`FASTMATH` / :data:`FASTMATH_INLINE`: the Weiszfeld sweep's approximate reciprocal square
  root, reciprocal division and fused multiply-add (``afn``, ``arcp``, ``contract``), only where
  the result feeds the σ = 150 mm pair weights.
- :data:`PYTHON_ERRORS`: numba's default error model (a division by zero raises
  ``ZeroDivisionError``), for the Procrustes fit and the keypoint-file decoding.
"""

from __future__ import annotations

import os

# OpenMP threads that spin while idle steal the cores from the busy ones on a shared machine
# (2 spinning threads ran slower than 1 under load); must be set before numba loads OpenMP
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

OPT = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")
INLINE = dict(OPT, inline="always")
FASTMATH = dict(cache=True, nogil=True, error_model="numpy", fastmath={"afn", "arcp", "contract"})
FASTMATH_INLINE = dict(FASTMATH, inline="always")
PYTHON_ERRORS = dict(cache=True, nogil=True)
