"""Keep numba's on-disk cache of compiled kernels consistent with their sources.

numba (``cache=True``) checks only the file that defines a cached function: a kernel compiled
with a function from another file (the lens model in :mod:`mvbench.lens`, a stage in a sibling
module) links that function's code into its own, and keeps running the old code after the other
file changed (numba 0.68 stamps a cache entry with its own file's content hash, earlier versions
with its mtime; neither sees the other file). So a digest of every source the kernels are
compiled from is kept beside numba's cache; when it changes, the cache index of every compiled
function of those modules is emptied (numba's ``Cache.flush``, wherever its locator put the
cache), so each is compiled afresh on first use. The compile options (:mod:`mvbench._numba`) are
part of every digest: they live in that file, not beside the kernels, and numba's cache entry does
not record them. Where the cache is (a writable folder on a read-only install) is chosen when
mvbench is imported, :mod:`mvbench._kernel_cache`.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Sequence

import numba

from mvbench import _atomic, _digest, _numba


def _sources_key(sources: Sequence[Path]) -> str:
    return _digest.key(
        numba.__version__, *(part for src in sorted(sources) for part in (src.name, src.read_bytes()))
    )


def refresh_if_sources_changed(modules: Sequence[ModuleType], stamp: Path) -> bool:
    """Empty the numba cache of every cached function defined in ``modules`` if the digest of
    their source files (and :mod:`mvbench._numba`'s) differs from the one in ``stamp`` (then write it); returns whether it did.
    Call it after importing the modules and before their functions are first called. Read-only
    installs (nothing can be written) are left as they are: their sources do not change either."""
    digest = _sources_key({Path(m.__file__) for m in modules} | {Path(_numba.__file__)})
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for mod in modules:
            for obj in vars(mod).values():
                cache = getattr(obj, "_cache", None)
                if isinstance(obj, numba.core.dispatcher.Dispatcher) and hasattr(cache, "flush"):
                    cache.flush()  # an empty index: numba compiles on first use and saves again
        _atomic.write_text(stamp, digest)
    except OSError:
        return False
    return True
