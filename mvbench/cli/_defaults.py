"""Option defaults from a cohort's ``mvbench.toml`` (:mod:`mvbench.settings`), for the commands."""

from __future__ import annotations

from pathlib import Path

import typer

from mvbench.settings import Settings


def settings_for(path: str | Path | None) -> Settings:
    """The ``mvbench.toml`` that applies to ``path`` (empty when there is none or ``path`` does not
    exist: the command's own check names the missing path)."""
    from mvbench.settings import find_settings

    return find_settings(path) if path is not None and Path(path).exists() else Settings()


def from_settings(given, key: str, settings: Settings, fallback=None):
    """``given`` when the option was given; else ``settings``' value of ``key`` (said on stderr, so
    a run's log shows where a name came from); else ``fallback``."""
    if given is not None:
        return given
    value = settings.get(key)
    if value is None:
        return fallback
    typer.echo(f"{key}: {value} ({settings.origin(key)} in {settings.path})", err=True)
    return value
