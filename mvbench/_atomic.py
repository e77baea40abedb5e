"""Atomic file writes: a temp file in the destination folder, then ``os.replace``.

An interrupted run never leaves a truncated output that a later run would trust. A temporary is
named ``.<name>.<pid>-<host>.<random>.tmp`` (``host``: a tag of the machine's name; a writer that picks
its format from the name gets that extension after ``.tmp``, e.g. ``.tmp.mp4``): one left by a
process that was killed (SIGKILL, a power cut) is recognised by its dead writer on this machine and
removed by the next run (:func:`remove_stale`); one of another machine's process (a cluster worker
writing to a shared file system) is never judged from here.
Files get the mode an ordinary ``open()`` would give them (0666 less the umask: 0644 under
umask 022), not ``mkstemp``'s private 0600, so a lab's other users can read tables and checkpoints.
Every rename of a finished file onto its name in the library goes through this module
(:func:`atomic_path`, :func:`replace`, :func:`move`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import socket
import tempfile
import zipfile
from pathlib import Path
from typing import Iterator

import numpy as np


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux ``/proc``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, hence the /proc path first)
    os.umask(mask)
    return mask


def file_mode(executable: bool = False) -> int:
    """0666 (0777 for folders and executables) less the umask."""
    return (0o777 if executable else 0o666) & ~current_umask()


TMP_SUFFIX = ".tmp"
# SHA-1 of the host name: the tag earlier runs left in their names (hashlib here, not mvbench._digest,
# which writes its store through this module)
HOST_TAG = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]
#: a temporary of :func:`atomic_path` (with its ``suffix``, if any)
_TEMPORARY = re.compile(
    r"^\.(?P<name>.+)\.(?P<pid>\d+)-(?P<host>[0-9a-f]{8})\.[a-z0-9_]{8}\.tmp(\.[a-z0-9]+)?$"
)


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (True when it cannot tell)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process (PermissionError), or cannot tell: keep its file
        return True
    return True


def remove_stale(folder: str | os.PathLike, recursive: bool = True) -> list[Path]:
    """Delete the temporaries of :func:`atomic_path` under ``folder`` written on this machine by a
    process that no longer runs; returns them. Call it holding the folder's writer lock
    (:mod:`mvbench._lock`), so no other run of the toolkit is writing there."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = list(folder.rglob(".*.tmp*") if recursive else folder.glob(".*.tmp*"))
    removed = []
    for p in found:
        m = _TEMPORARY.match(p.name)
        if m is None or m["host"] != HOST_TAG or process_alive(int(m["pid"])):
            continue
        try:
            if p.is_dir() and not p.is_symlink():  # a staging folder (:func:`staging_dir`)
                shutil.rmtree(p)
            else:
                p.unlink()
        except (FileNotFoundError, IsADirectoryError, PermissionError):
            continue
        removed.append(p)
    return removed


@contextlib.contextmanager
def staging_dir(beside: str | os.PathLike) -> Iterator[Path]:
    """A fresh folder beside ``beside`` (named as :func:`atomic_path`'s temporaries, so a killed
    writer's is found by :func:`remove_stale`), removed with what is left in it when the block ends:
    for a set of files written in full before any is moved into place (:func:`replace`)."""
    beside = Path(beside)
    beside.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(
        tempfile.mkdtemp(
            prefix=f".{beside.name}.{os.getpid()}-{HOST_TAG}.", suffix=TMP_SUFFIX, dir=beside.parent
        )
    )
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    Args:
        path: the file to write.
        suffix: an extension ending the temporary's name (``".mp4"``, ``".c3d"``, ``".yml"``), for
            writers that pick their format from the name; the yielded file exists (empty).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.{os.getpid()}-{HOST_TAG}.", suffix=TMP_SUFFIX + suffix, dir=path.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, file_mode())
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def save_npz(
    path: str | os.PathLike, *, compressed: bool = True, deflate: tuple[str, ...] = (), **arrays
) -> None:
    """``np.savez_compressed`` (or ``np.savez`` with ``compressed=False``, much faster for noisy
    float data that barely compresses) to ``path`` atomically (the name is kept exactly, no
    ``.npz`` added). ``deflate``: members compressed even when ``compressed=False`` (e.g. boolean
    masks, which shrink ~20×); ``np.load`` reads the mixed file as usual."""
    with atomic_path(path) as tmp:
        if not deflate or compressed:
            with open(tmp, "wb") as fh:  # straight to the file: no in-memory copy
                (np.savez_compressed if compressed else np.savez)(fh, **arrays)
            return
        with zipfile.ZipFile(tmp, "w", allowZip64=True) as zf:
            for name, value in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED if name in deflate else zipfile.ZIP_STORED
                with zf.open(info, "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)


def replace(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Move a finished file onto ``dst`` in one step (``os.replace``; both on one file system),
    with the mode :func:`atomic_path` gives its files."""
    os.chmod(src, file_mode())
    move(src, dst)


def move(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Move a finished file onto ``dst`` in one step, keeping its mode (``os.replace``; both on one
    file system): a file written here already, e.g. a table of a staged set moved into place."""
    os.replace(src, dst)
