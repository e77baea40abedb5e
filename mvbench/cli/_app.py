"""How the ``mvbench`` console script runs a command: ``--debug`` anywhere on the command line,
SIGTERM raised as :class:`Terminated`, every exception mapped to an exit code and one line on
stderr (``docs/cli.md``, "Exit codes")."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import typer

COMPLETE_VAR = "_MVBENCH_COMPLETE"
EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


class Terminated(BaseException):
    """SIGTERM (``kill``, a batch system's time limit) raised in the main thread, so every ``finally``
    runs (temporaries removed, locks released) as for Ctrl-C; not an ``Exception``, so no handler
    for errors swallows it."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def _sigterm_raises():
    """Install :func:`_on_sigterm` where SIGTERM has its default action (not where a caller chose
    to ignore it); returns the handler to restore, or None."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.getsignal(signal.SIGTERM)
    if previous is not signal.SIG_DFL:
        return None
    signal.signal(signal.SIGTERM, _on_sigterm)
    return previous


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """A block in which SIGTERM raises :class:`Terminated` (:func:`_sigterm_raises`); the previous
    handler is restored on exit."""
    previous = _sigterm_raises()
    try:
        yield
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


def split_debug(args: list[str]) -> tuple[list[str], bool]:
    """``(args without --debug, whether it was given)``: ``--debug`` may come anywhere before a ``--``
    (after the subcommand too); it is handed to the root command, which is where it is defined."""
    end = args.index("--") if "--" in args else len(args)
    debug = "--debug" in args[:end]
    rest = [a for a in args[:end] if a != "--debug"] + args[end:]
    return (["--debug", *rest] if debug else rest), debug


HELP_OPTIONS = ["-h", "--help"]


def invoke(make_command: Callable[[], Any], args: list[str], debug: bool) -> int:
    """Build the click command (``make_command()``) and run it on ``args``; returns the exit code,
    every exception mapped to its code and one line on stderr (``mvbench.cli.main``)."""
    import traceback

    from mvbench.errors import InputError

    Exit, Abort, ClickException = _click_exceptions()
    try:
        cmd = make_command()
        if os.environ.get(COMPLETE_VAR):
            cmd._main_shell_completion({}, "mvbench", COMPLETE_VAR)  # exits with the completion's status
        with cmd.make_context("mvbench", args) as ctx:
            cmd.invoke(ctx)
    except SystemExit as exc:  # --install-completion, --show-completion, the completion hook
        return exc.code if isinstance(exc.code, int) else (EXIT_OK if exc.code is None else EXIT_INTERNAL)
    except InputError as exc:
        if debug:
            traceback.print_exc()
        typer.echo(f"mvbench: error: {exc}", err=True)
        return EXIT_INPUT
    except (KeyboardInterrupt, *Abort):
        typer.echo(
            "mvbench: interrupted (Ctrl-C); outputs already complete are kept, nothing half-written", err=True
        )
        return EXIT_INTERRUPTED
    except Terminated:
        typer.echo(
            "mvbench: terminated (SIGTERM); outputs already complete are kept, nothing half-written", err=True
        )
        return EXIT_TERMINATED
    except Exit as exc:
        return int(exc.exit_code)
    except ClickException as exc:
        exc.show()
        return int(exc.exit_code) if exc.exit_code else EXIT_INPUT
    except BrokenPipeError:  # `mvbench ... | head`
        return EXIT_INTERNAL
    except MemoryError:
        typer.echo("mvbench: error: out of memory (use smaller batches or fewer workers)", err=True)
        return EXIT_INTERNAL
    except Exception as exc:  # noqa: BLE001 - the last line of defence: never a traceback for users
        if debug:
            traceback.print_exc()
        where = ""
        tb = traceback.extract_tb(exc.__traceback__)
        if tb:
            where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}"
        typer.echo(
            f"mvbench: internal error: {type(exc).__name__}: {exc}{where} "
            f"(a bug: please report it; run again with --debug for the traceback)",
            err=True,
        )
        return EXIT_INTERNAL
    return EXIT_OK


def _click_exceptions() -> tuple[tuple, tuple, tuple]:
    """``(Exit, Abort, ClickException)`` classes of click and of Typer (which vendors its own copy of
    click from 0.20 on): a command may raise either, depending on what it imports."""
    import click

    exit_, abort, click_exc = [click.exceptions.Exit], [click.exceptions.Abort], [click.ClickException]
    for name, bucket in (("Exit", exit_), ("Abort", abort)):
        if hasattr(typer, name):
            bucket.append(getattr(typer, name))
    try:
        from typer._click.exceptions import ClickException as VendoredClickException
    except ImportError:
        pass
    else:
        click_exc.append(VendoredClickException)
    return tuple(exit_), tuple(abort), tuple(click_exc)
