"""The one TOML reader: every TOML file mvbench reads goes through :func:`load_toml` (the parsed
document, or the parser's own error for callers that report it themselves, such as format
detection) or :func:`read_toml` (a user's file: a one-line :class:`~mvbench.errors.InputError`
naming the file when it is missing, unreadable or not TOML)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

TOMLDecodeError = tomllib.TOMLDecodeError


def load_toml(path: str | os.PathLike) -> dict[str, Any]:
    """The parsed file; raises ``OSError`` or :data:`TOMLDecodeError` as they come."""
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def parse_toml(text: str) -> dict[str, Any]:
    """TOML text to a dict; raises :data:`TOMLDecodeError`."""
    return tomllib.loads(text)


def read_toml(path: str | os.PathLike, what: str = "file") -> dict[str, Any]:
    """Read a TOML file the user gave, with one-line errors.

    Args:
        path: the file.
        what: what the file is, for the message (``"config file"`` → "config file not found").

    Raises:
        InputError: the file is missing, unreadable or not valid TOML (message names the file).
    """
    from mvbench.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} not found")
    try:
        return load_toml(path)
    except TOMLDecodeError as exc:
        raise InputError(path, f"invalid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read {what} ({exc})") from None
