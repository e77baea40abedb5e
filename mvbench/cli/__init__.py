"""The ``mvbench`` console script (DESIGN §8).

Each command lives in its own module under ``mvbench/cli/`` and imports its heavy dependencies
inside the command body, so ``mvbench --help`` stays fast. Bad input (:class:`InputError`) is
printed as one line on stderr with exit code 2 — never a traceback.
"""

from __future__ import annotations

import sys

import typer

app = typer.Typer(
    name="mvbench",
    help="Multi-view markerless pose evaluation and distillation for infant video.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Multi-view markerless pose evaluation and distillation for infant video."""


from mvbench.cli import validate as _validate  # noqa: E402,F401

for _mod in ("synth", "triangulate", "calibrate", "evaluate", "report", "distill", "demo", "importing", "export", "predict"):
    try:  # commands land one issue at a time; a module not written yet is simply absent
        __import__(f"mvbench.cli.{_mod}")
    except ModuleNotFoundError as _exc:
        if _exc.name != f"mvbench.cli.{_mod}":
            raise


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning :class:`InputError` into one line and exit code 2."""
    import click

    from mvbench.errors import InputError

    try:
        app(args=argv, standalone_mode=False)
    except InputError as exc:
        typer.echo(f"mvbench: error: {exc}", err=True)
        return 2
    except click.exceptions.Abort:
        typer.echo("mvbench: aborted", err=True)
        return 130
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:
        exc.show()
        return 2
    return 0


def run() -> None:
    sys.exit(main())
