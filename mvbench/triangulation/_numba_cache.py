"""The numba kernel cache's consistency check lives in :mod:`mvbench._numba_cache`; these names
stay importable from here for the modules that still do."""

from mvbench._numba_cache import cold_kernels as cold_kernels
from mvbench._numba_cache import is_compiled as is_compiled
from mvbench._numba_cache import refresh_if_sources_changed as refresh_if_sources_changed
