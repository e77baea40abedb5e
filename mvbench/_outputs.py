"""The output paths a command writes (``--out``, ``--report``, ``--out-source``, ``--mp4``), checked
once before any work, so that a user's mistake is one line naming the option — never a traceback
after minutes of work, never an input overwritten.

:func:`check_output` refuses, naming the option and the path:

- a path that exists as the wrong kind (a file where a folder is written, or the reverse), a
  symbolic link loop or a broken link;
- a path whose parent (or an ancestor) is a file;
- a place nothing can be written to (a read-only file system, ``/proc``, no permission): found by
  creating and removing a probe folder in the nearest folder that exists, which is what the write
  itself would need (``os.access`` would say yes to root on a read-only mount);
- a path that is one of the command's inputs (``export --out`` naming the triangulation it reads).
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from mvbench.errors import InputError

KINDS = ("dir", "file")


def _kind_of(path: Path) -> str | None:
    """``dir``, ``file``, ``loop`` (a symbolic link loop), ``broken`` (a link to nothing) or None
    (nothing there, or not reachable)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "loop"
        return "broken" if os.path.islink(path) else None
    return "dir" if stat.S_ISDIR(st.st_mode) else "file"


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _nearest_existing(path: Path) -> Path:
    for anc in [path, *path.parents]:
        if _kind_of(anc) is not None:
            return anc
    return Path(path.anchor or ".")


def probe_writable(folder: Path) -> str | None:
    """None when a folder can be created (and removed) in ``folder``, else why not."""
    try:
        probe = tempfile.mkdtemp(prefix=".mvbench-probe.", dir=folder)
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    try:
        os.rmdir(probe)
    except OSError:
        pass
    return None


def check_output(
    path: str | os.PathLike, option: str, kind: str = "dir", inputs: Iterable[str | os.PathLike | None] = ()
) -> Path:
    """Refuse an output path the command could not or must not write (module docstring).

    Args:
        path: the path given.
        option: the option that named it (``--out``), said in the message.
        kind: ``dir`` (a folder the command creates or writes into) or ``file``.
        inputs: the command's input files and folders (None entries ignored): the output may not be one.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        InputError: naming the path and the option.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    path = Path(path)
    if not str(path):
        raise InputError(None, f"{option} is empty")
    want = "folder" if kind == "dir" else "file"
    there = _kind_of(path)
    if there == "loop":
        what = "is a symbolic link loop" if os.path.islink(path) else "passes through a symbolic link loop"
        raise InputError(path, f"{option} {what}; give a real {want}")
    if there == "broken":
        raise InputError(
            path, f"{option} is a symbolic link to nothing ({os.readlink(path)}); give a real {want}"
        )
    if there == "file" and kind == "dir":
        raise InputError(path, f"{option} is a file; give a folder (the command writes several files in it)")
    if there == "dir" and kind == "file":
        raise InputError(path, f"{option} is a folder; give a file name")
    for given in inputs:
        if given is not None and _same(path, Path(given)):
            raise InputError(
                path,
                f"{option} is an input of this command ({given}): writing it would destroy "
                f"what is read; give another {want}",
            )
    anc = _nearest_existing(path if there is None else (path if kind == "dir" else path.parent))
    if _kind_of(anc) != "dir":
        raise InputError(path, f"{option}: {anc} is a file, not a folder, so nothing can be written under it")
    why = probe_writable(anc)
    if why is not None:
        where = "in it" if anc == path else f"in {anc}"
        raise InputError(path, f"{option} is not writable (cannot create files {where}: {why})")
    return path
