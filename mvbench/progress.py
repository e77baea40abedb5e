"""How a long library call reports progress without drawing on the terminal.

A library function that loops over work takes ``progress: Progress = SILENT`` and reports through it;
the command line passes an object that draws Rich bars (``mvbench.cli._progress.RichProgress``), a
notebook or a batch script may pass its own. Two methods make the protocol::

    with progress.task("evaluating", total=len(recordings)) as task:
        for rec in recordings:
            ...
            task.advance()               # one unit of work done
            task.advance(note="loss 0.3")  # optionally with a short status text

A task is a bounded loop: ``total`` units, of which ``completed`` are done before the first advance
(a resumed training run). Tasks are opened one after another, never nested.

Library functions also accept ``False`` (or ``None``) as :data:`SILENT`, through
:func:`as_progress`. ``True`` is refused: the library never draws, the caller passes the bar.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import ContextManager, Protocol, runtime_checkable


class Task(Protocol):
    """One open task of a :class:`Progress`."""

    def advance(self, n: int = 1, *, note: str = "") -> None:
        """``n`` more units done; ``note`` is a short status text shown beside the count until the
        next advance replaces it (``""``: none)."""


@runtime_checkable
class Progress(Protocol):
    """Receives the progress of a library call (module docstring)."""

    def task(self, description: str, total: int, *, completed: int = 0) -> ContextManager[Task]:
        """A context manager for a loop of ``total`` units, ``completed`` of them already done;
        it yields the :class:`Task` to advance and closes the task on exit (also on an error)."""


class _SilentTask:
    def advance(self, n: int = 1, *, note: str = "") -> None:
        pass


class Silent:
    """A :class:`Progress` that reports nothing (the default of every library function)."""

    def task(self, description: str, total: int, *, completed: int = 0) -> ContextManager[Task]:
        return contextlib.nullcontext(_SilentTask())

    def __repr__(self) -> str:
        return "SILENT"


SILENT = Silent()


class Callback:
    """A :class:`Progress` that calls ``fn(description, completed, total, note)`` after every advance
    (for a log line, a notebook widget or a test).

    Example:
        >>> seen = []
        >>> with Callback(lambda *a: seen.append(a)).task("evaluating", 2) as t:
        ...     t.advance(); t.advance(note="last")
        >>> seen
        [('evaluating', 1, 2, ''), ('evaluating', 2, 2, 'last')]
    """

    def __init__(self, fn: Callable[[str, int, int, str], None]):
        self.fn = fn

    @contextlib.contextmanager
    def task(self, description: str, total: int, *, completed: int = 0) -> Iterator[Task]:
        yield _CallbackTask(self.fn, description, int(total), int(completed))


class _CallbackTask:
    def __init__(
        self, fn: Callable[[str, int, int, str], None], description: str, total: int, completed: int
    ):
        self.fn, self.description, self.total, self.completed = fn, description, total, completed

    def advance(self, n: int = 1, *, note: str = "") -> None:
        self.completed += n
        self.fn(self.description, self.completed, self.total, note)


def as_progress(progress: Progress | bool | None) -> Progress:
    """``progress`` as a :class:`Progress`: ``None`` and ``False`` (the former boolean flag) are
    :data:`SILENT`.

    Raises:
        TypeError: ``True`` (the library draws no bar: pass one, e.g. the CLI's
            ``mvbench.cli._progress.RichProgress()``), or an object without ``task``.
    """
    if progress is None or progress is False:
        return SILENT
    if progress is True:
        raise TypeError(
            "progress=True: library functions draw no bars; pass a Progress object "
            "(mvbench.progress; the command line's Rich bars are "
            "mvbench.cli._progress.RichProgress()) or leave it out for none"
        )
    if not isinstance(progress, Progress):
        raise TypeError(
            f"progress must be a mvbench.progress.Progress (with a task method), got {progress!r}"
        )
    return progress
