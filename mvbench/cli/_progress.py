"""Progress for the commands: a Rich bar on a terminal, a plain line per step when the output is a
file or a pipe (a log then shows where a long run is), and a console that never wraps log lines."""

from __future__ import annotations

import contextlib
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

        with Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[note]}"),
                      TimeRemainingColumn(), console=Console(file=stream), transient=False) as bar:
            task = bar.add_task(what, total=total, note="")
            yield lambda note="": bar.update(task, advance=1, note=note)
        return
    done = 0

    def step(note: str = "") -> None:
        nonlocal done
        done += 1
        print(f"{what}: {done}/{total}" + (f" {note}" if note else ""), file=stream, flush=True)

    yield step
