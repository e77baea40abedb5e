"""Where numba keeps mvbench's compiled kernels (``cache=True``), chosen when mvbench is imported.

numba caches a compiled function beside its source (``__pycache__``) or in the user's cache folder
(``~/.cache/numba``); where neither can be written — a read-only install (a container image, a
site-packages owned by root) run by a user without a writable home — its ``cache=True`` functions
fail at import ("cannot cache function …: no locator available"). So, before any mvbench kernel is
defined (this runs first in ``mvbench/__init__.py``), the places numba would use are probed and,
when none is writable, numba is pointed at a folder in the system's temporary directory
(``NUMBA_CACHE_DIR``, inherited by worker processes); where nothing at all can be written, the
kernels compile in memory on every run without a disk cache. Either way one line on stderr says so.
A ``NUMBA_CACHE_DIR`` the user set is never overridden. Keeping the cache consistent with the
sources is :mod:`mvbench._numba_cache`'s part. The choice is made once, when this
module is first imported.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ENV = "NUMBA_CACHE_DIR"


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".mvbench-probe.", dir=folder)
    except OSError:
        return False
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError:
        pass
    return True


def _user_cache() -> Path:
    """numba's user-wide cache folder (its own rule: ``$XDG_CACHE_HOME`` or ``~/.cache``, then ``numba``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return Path(base) / "numba"


def _fallback() -> Path | None:
    """A folder of this user's in the system's temporary directory, or None when there is none."""
    try:
        tmp = tempfile.gettempdir()
    except (FileNotFoundError, OSError):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    folder = Path(tmp) / f"mvbench-numba-cache-{uid}"
    return folder if _writable(folder) else None


def choose_cache_dir(package: Path | None = None) -> str | None:
    """Point numba at a writable cache folder when its own places are not; returns the line said
    on stderr (None when nothing had to change)."""
    if os.environ.get(ENV):
        return None
    package = Path(__file__).resolve().parent if package is None else Path(package)
    if _writable(package / "__pycache__") or _writable(_user_cache()):
        return None
    folder = _fallback()
    if folder is not None:
        os.environ[ENV] = str(folder)
        if "numba" in sys.modules:  # numba read its settings when it was imported
            import numba

            numba.config.CACHE_DIR = str(folder)
        line = (
            f"mvbench: numba cannot cache compiled kernels beside the installed package ({package}) or in "
            f"{_user_cache()}; caching them in {folder} (set {ENV} to choose a folder)"
        )
    else:
        import numba.core.dispatcher

        numba.core.dispatcher.Dispatcher.enable_caching = lambda self: (
            None
        )  # its NullCache stays: no disk cache
        line = (
            f"mvbench: nothing can be written for numba's cache of compiled kernels (the installed package "
            f"{package}, {_user_cache()}, a temporary folder): kernels are compiled on every run (set {ENV} "
            f"to a writable folder to keep them)"
        )
    print(line, file=sys.stderr, flush=True)
    return line


CHOSEN = choose_cache_dir()  # the line said, or None
