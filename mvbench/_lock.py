"""One writer per output folder: an advisory lock (``fcntl.flock``) on a lock file in the folder,
holding the writer's pid, host and command line.

A second run into the same folder exits 2 at once naming the first (``another mvbench evaluate
(pid 4242) is writing DIR``) or, with ``wait``, says so and waits for it. The lock dies with its
process (the kernel releases it, even after SIGKILL), so a crashed run never blocks the next; the
lock file itself is removed on release, and so is the folder when the lock created it and the
run left it empty. Once the lock is held, the temporaries that killed runs
left in the folder are removed (:func:`mvbench._atomic.remove_stale`): nobody else is writing there.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from mvbench import _atomic
from mvbench.errors import InputError

LOCK_NAME = ".mvbench.lock"


def _holder(path: Path) -> str:
    """``mvbench evaluate (pid 4242)`` from a lock file's contents (``another run`` when unreadable)."""
    try:
        fields = dict(
            line.split("=", 1) for line in path.read_text(encoding="utf-8").splitlines() if "=" in line
        )
    except OSError:
        return "another run"
    who = fields.get("command", "a run").strip()
    pid, host = fields.get("pid", "?").strip(), fields.get("host", "").strip()
    on = f" on {host}" if host and host != socket.gethostname() else ""
    return f"{who} (pid {pid}{on})"


def _open_locked(path: Path, blocking: bool) -> int | None:
    """An fd holding the lock on ``path``, or None when another process holds it (non-blocking).

    The file is unlinked by its holder on release; a waiter that got the lock on an unlinked file
    tries again on the new one (``st_ino`` differs), so two runs never both hold 'the' lock.
    """
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except FileNotFoundError:  # the folder a finished holder had created was removed with it
            path.parent.mkdir(parents=True, exist_ok=True)
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # released and removed while we waited: lock the file that is there now


@contextlib.contextmanager
def writer_lock(
    folder: str | os.PathLike,
    command: str,
    *,
    wait: bool = False,
    what: str | None = None,
    name: str = LOCK_NAME,
    notify: Callable[[str], None] | None = None,
    clean: str | os.PathLike | None = None,
) -> Iterator[Path]:
    """Hold the writer lock of ``folder`` (created if absent) while the block runs.

    Args:
        folder: the output folder.
        command: what is writing, e.g. ``mvbench evaluate`` (written in the lock file, said to others).
        wait: wait for another writer to finish instead of refusing.
        what: how to name the folder in messages (default ``folder`` itself).
        name: the lock file's name in ``folder`` (several kinds of output may share a folder).
        notify: called with the waiting message (default: printed on stderr).
        clean: the folder whose stale temporaries are removed once the lock is held (default
            ``folder``; a lock file kept beside the folder it guards names that folder here).

    Raises:
        InputError: another process holds the lock and ``wait`` is False.
    """
    folder = Path(folder)
    path = folder / name
    where = what or str(folder)
    created = [p for p in [folder, *folder.parents] if not p.exists()]  # removed again if left empty
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = _open_locked(path, blocking=False)
    except OSError as exc:
        raise InputError(path, f"cannot create the writer lock of {where} ({exc.strerror or exc})") from None
    if fd is None:
        holder = _holder(path)
        if not wait:
            raise InputError(
                folder,
                f"another {holder} is writing {where}; wait for it to finish (or pass --wait to wait for it)",
            )
        (notify or _stderr)(f"waiting for {holder}, which is writing {where} …")
        t0 = time.monotonic()
        fd = _open_locked(path, blocking=True)
        (notify or _stderr)(f"{where}: the other run finished after {time.monotonic() - t0:.0f} s; starting")
    try:
        text = (
            f"pid={os.getpid()}\nhost={socket.gethostname()}\ncommand={command}\nstarted={time.time():.0f}\n"
        )
        os.ftruncate(fd, 0)
        os.pwrite(fd, text.encode("utf-8"), 0)
        _atomic.remove_stale(folder if clean is None else clean)
        yield path
    finally:
        try:
            path.unlink()  # before the unlock: a waiter then finds the inode gone and retries
        except FileNotFoundError:
            pass
        os.close(fd)
        for p in created:  # a run that wrote nothing leaves no new folder behind
            try:
                p.rmdir()
            except OSError:
                break


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
