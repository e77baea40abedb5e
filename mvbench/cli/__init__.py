"""The ``mvbench`` console script (the commands and their conventions: ``docs/cli.md``).

Each command lives in its own module under ``mvbench/cli/`` and imports its heavy dependencies
inside the command body, so ``mvbench --help`` stays fast. Bad input (:class:`InputError`) is
printed as one line on stderr with exit code 2 — never a traceback.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer

COMPLETE_VAR = "_MVBENCH_COMPLETE"

app = typer.Typer(
    name="mvbench",
    help="Multi-view markerless pose evaluation and distillation for infant video.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},  # HELP_OPTIONS
)


def _version(value: bool) -> None:
    if value:
        from mvbench import __version__

        typer.echo(f"mvbench {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="show the Python traceback of an error (for bug reports); "
                                                      "accepted anywhere on the command line"),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="print the version"),
) -> None:
    """Multi-view markerless pose evaluation and distillation for infant video."""
    del debug, version  # main() takes --debug out of the arguments itself: it must know before any command runs


from mvbench.cli import validate as _validate  # noqa: E402,F401

# each module registers its commands on `app`; heavy imports stay inside the command bodies
for _mod in ("synth", "triangulate", "calibrate", "evaluate", "report", "distill", "demo", "importing", "export", "predict",
             "overlay", "calibration"):
    __import__(f"mvbench.cli.{_mod}")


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


def split_debug(args: list[str]) -> tuple[list[str], bool]:
    """``(args without --debug, whether it was given)``: ``--debug`` may come anywhere before a ``--``
    (after the subcommand too); it is handed to the root command, which is where it is defined."""
    end = args.index("--") if "--" in args else len(args)
    debug = "--debug" in args[:end]
    rest = [a for a in args[:end] if a != "--debug"] + args[end:]
    return (["--debug", *rest] if debug else rest), debug


def command():
    """The click command tree of :data:`app`, its help in the usual form: boolean flags without a
    value, other options and arguments with their name in capitals (``--out OUT``, ``COHORT``)."""
    cmd = typer.main.get_command(app)
    _conventional_metavars(cmd)
    return cmd


HELP_OPTIONS = ["-h", "--help"]


_METAVARS = {"int": "N", "integer": "N", "float": "X", "str": "TEXT", "text": "TEXT", "path": "PATH"}


def _conventional_metavars(cmd) -> None:
    help_option = cmd.get_help_option(cmd.context_class(cmd, info_name=cmd.name, help_option_names=HELP_OPTIONS))
    for param in [*cmd.params, *([help_option] if help_option is not None else [])]:
        if param.metavar is None and param.name:
            # Typer's own would be "<bool>" for a flag (which takes no value), "<list[str]>", "<int range>"
            param.metavar = "" if getattr(param, "is_flag", False) else _metavar(param)
    for sub in getattr(cmd, "commands", {}).values():
        _conventional_metavars(sub)


def _metavar(param) -> str:
    """An argument's name in capitals (``COHORT``); an option's value type (``N``, ``X``, ``TEXT``,
    ``PATH``), from click's type or (Typer ≥ 0.20) the annotation; else its name in capitals."""
    if param.param_type_name == "argument":
        return param.name.upper()
    kind = getattr(getattr(param, "type", None), "name", None)
    if kind is None:
        annotation = getattr(getattr(param, "type_descriptor", None), "annotation", None)
        while getattr(annotation, "__args__", None):  # list[str] -> str
            annotation = annotation.__args__[0]
        kind = getattr(annotation, "__name__", None)
    kind = str(kind).lower().replace(" range", "")
    return _METAVARS.get("path" if kind.endswith("path") else kind, param.name.upper())


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (``docs/cli.md``, "Exit codes").

    0 success; 2 bad input or usage (one line naming the file and the problem); 130 interrupted
    (Ctrl-C); 143 terminated (SIGTERM); 1 an internal error (one line; ``--debug`` prints the
    traceback). The click command is invoked directly (not through Typer's standalone wrapper), so
    no exception type is swallowed and every exit code a command raises is returned. With ``_MVBENCH_COMPLETE`` set
    (the shell's completion hook) it prints completions instead.
    """
    args, debug = split_debug(list(sys.argv[1:] if argv is None else argv))
    previous = _sigterm_raises()
    try:
        return _main(args, debug)
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


def _main(args: list[str], debug: bool) -> int:
    import traceback

    from mvbench.errors import InputError

    Exit, Abort, ClickException = _click_exceptions()
    try:
        cmd = command()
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
        typer.echo("mvbench: interrupted (Ctrl-C); outputs already complete are kept, nothing half-written",
                   err=True)
        return EXIT_INTERRUPTED
    except Terminated:
        typer.echo("mvbench: terminated (SIGTERM); outputs already complete are kept, nothing half-written",
                   err=True)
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
        typer.echo(f"mvbench: internal error: {type(exc).__name__}: {exc}{where} "
                   f"(a bug: please report it; run again with --debug for the traceback)", err=True)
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


def run() -> None:
    sys.exit(main())
