"""Progress for the commands: the Rich bars the library's :class:`mvbench.progress.Progress` reports
into (:class:`RichProgress`), a Rich bar or a plain line per step for the commands' own loops
(:func:`steps`: a log then shows where a long run is), and a console that never wraps log lines."""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterator


def console(stderr: bool = False):
    """A Rich console for log lines: on a terminal as wide as it is; piped, lines are never wrapped
    (Rich would break them at 80 columns, mid-sentence)."""
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    return Console(stderr=stderr, soft_wrap=not stream.isatty())


@contextlib.contextmanager
def steps(what: str, total: int, stream=None) -> Iterator[Callable[[str], None]]:
    """``with steps("overlay", n) as step: ... step("frame 120")``: a bar on a terminal, else one
    line ``what: k/n note`` per step on stderr (``stream``)."""
    stream = sys.stderr if stream is None else stream
    if stream.isatty():
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(
            TextColumn(what),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[note]}"),
            TimeRemainingColumn(),
            console=Console(file=stream),
            transient=False,
        ) as bar:
            task = bar.add_task(what, total=total, note="")
            yield lambda note="": bar.update(task, advance=1, note=note)
        return
    done = 0

    def step(note: str = "") -> None:
        nonlocal done
        done += 1
        print(f"{what}: {done}/{total}" + (f" {note}" if note else ""), file=stream, flush=True)

    yield step


@functools.cache
def _remaining_and_note_column() -> type:
    """A Rich column: the time left, then the task's note if it has one (no trailing blank when it
    has none, so a bar without notes reads as Rich's own ``TimeRemainingColumn``)."""
    from rich.progress import ProgressColumn, TimeRemainingColumn
    from rich.text import Text

    class RemainingAndNote(ProgressColumn):
        def __init__(self):
            super().__init__()
            self._remaining = TimeRemainingColumn()

        def render(self, task) -> Text:
            text = self._remaining.render(task)
            note = task.fields.get("note", "")
            return Text.assemble(text, " ", note) if note else text

    return RemainingAndNote


class RichProgress:
    """A :class:`mvbench.progress.Progress` that draws each task as a Rich bar
    (``evaluating ━━━━ 3/8 0:00:12 note``) on stdout, or stderr with ``stderr=True``.

    Each task is its own bar, left on screen when done (``transient=True``: cleared). Written to a
    file or a pipe, Rich prints a task's final line once, when it closes. ``console``: a Rich console
    to draw on (a log's), instead of a new one on stdout or stderr.
    """

    def __init__(self, stderr: bool = False, *, console=None, transient: bool = False):
        self.stderr, self.console, self.transient = stderr, console, transient

    @contextlib.contextmanager
    def task(self, description: str, total: int, *, completed: int = 0) -> Iterator[_RichTask]:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            _remaining_and_note_column()(),
        )
        console = self.console if self.console is not None else Console(stderr=self.stderr)
        with Progress(*columns, console=console, transient=self.transient) as bar:
            yield _RichTask(bar, bar.add_task(description, total=total, completed=completed, note=""))


class _RichTask:
    def __init__(self, bar, task_id):
        self._bar, self._id = bar, task_id

    def advance(self, n: int = 1, *, note: str = "") -> None:
        self._bar.update(self._id, advance=n, note=note)


def progress_for(show: bool, stderr: bool = False):
    """The ``progress`` a command passes to the library: Rich bars, or
    :data:`mvbench.progress.SILENT` for ``--no-progress``."""
    from mvbench.progress import SILENT

    return RichProgress(stderr=stderr) if show else SILENT
