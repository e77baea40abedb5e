"""Keep numba's on-disk cache of the triangulation kernels consistent with their sources.

numba (``cache=True``) checks only the file that defines a cached function: a kernel compiled
with an inlined or linked function from another file (the lens model in :mod:`mvbench.lens`, a
stage in a sibling module) would keep running the old code after that other file changed. So a
digest of every source the kernels are compiled from is kept beside numba's cache; when it
changes, the sources' modification times are bumped, which makes numba recompile every one of
them (its index records each file's mtime and size).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Sequence

import numba


def refresh_if_sources_changed(sources: Sequence[Path], stamp: Path) -> bool:
    """Bump the mtimes of ``sources`` if their digest differs from the one in ``stamp`` (then
    write it); returns whether it did. Read-only installs (nothing can be written) are left as
    they are: their sources do not change either."""
    h = hashlib.sha256(numba.__version__.encode())
    for src in sorted(sources):
        h.update(src.name.encode())
        h.update(src.read_bytes())
    digest = h.hexdigest()
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for src in sources:
            os.utime(src)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:
        return False
    return True
