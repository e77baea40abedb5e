"""The ``mvbench`` console script (the commands and their conventions: ``docs/cli.md``).

Each command lives in its own module under ``mvbench/cli/`` and imports its heavy dependencies
inside the command body, so ``mvbench --help`` stays fast. Bad input (:class:`InputError`) is
printed as one line on stderr with exit code 2 — never a traceback.
"""

from __future__ import annotations

import sys

import typer

from mvbench.cli._app import COMPLETE_VAR as COMPLETE_VAR
from mvbench.cli._app import EXIT_INPUT as EXIT_INPUT
from mvbench.cli._app import EXIT_INTERNAL as EXIT_INTERNAL
from mvbench.cli._app import EXIT_INTERRUPTED as EXIT_INTERRUPTED
from mvbench.cli._app import EXIT_OK as EXIT_OK
from mvbench.cli._app import EXIT_TERMINATED as EXIT_TERMINATED
from mvbench.cli._app import HELP_OPTIONS as HELP_OPTIONS
from mvbench.cli._app import Terminated as Terminated
from mvbench.cli._app import split_debug as split_debug

app = typer.Typer(
    name="mvbench",
    help="Multi-view markerless pose evaluation and distillation for infant video.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": HELP_OPTIONS},
)


def _version(value: bool) -> None:
    if value:
        from mvbench import __version__

        typer.echo(f"mvbench {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(
        False,
        "--debug",
        help="show the Python traceback of an error (for bug reports); accepted anywhere on the command line",
    ),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version"
    ),
) -> None:
    """Multi-view markerless pose evaluation and distillation for infant video."""
    del (
        debug,
        version,
    )  # main() takes --debug out of the arguments itself: it must know before any command runs


from mvbench.cli import validate as _validate  # noqa: E402,F401

# each module registers its commands on `app`; heavy imports stay inside the command bodies
for _mod in (
    "synth",
    "triangulate",
    "calibrate",
    "evaluate",
    "report",
    "distill",
    "demo",
    "importing",
    "export",
    "predict",
    "overlay",
    "calibration",
):
    __import__(f"mvbench.cli.{_mod}")


def command():
    """The click command tree of :data:`app`, its help in the usual form: boolean flags without a
    value, other options and arguments with their name in capitals (``--out OUT``, ``COHORT``)."""
    cmd = typer.main.get_command(app)
    _conventional_metavars(cmd)
    return cmd


_METAVARS = {"int": "N", "integer": "N", "float": "X", "str": "TEXT", "text": "TEXT", "path": "PATH"}


def _conventional_metavars(cmd) -> None:
    help_option = cmd.get_help_option(
        cmd.context_class(cmd, info_name=cmd.name, help_option_names=HELP_OPTIONS)
    )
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
    from mvbench.cli._app import invoke, sigterm_raises

    args, debug = split_debug(list(sys.argv[1:] if argv is None else argv))
    with sigterm_raises():
        return invoke(command, args, debug)


def run() -> None:
    sys.exit(main())
