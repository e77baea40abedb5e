"""Atomic file writes: a temp file in the destination folder, then ``os.replace``.

An interrupted run never leaves a truncated output that a later run would trust.
Files get the mode an ordinary ``open()`` would give them (0666 less the umask: 0644 under
umask 022), not ``mkstemp``'s private 0600, so a lab's other users can read tables and checkpoints.
"""

from __future__ import annotations

import contextlib
import os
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


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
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


def save_npz(path: str | os.PathLike, *, compressed: bool = True, deflate: tuple[str, ...] = (), **arrays) -> None:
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
