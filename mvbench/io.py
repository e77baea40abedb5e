"""File I/O that every package shares: atomic writes, TOML reading, content digests.

The public face of ``mvbench._atomic``, ``mvbench.calibfiles._toml`` and ``mvbench._digest``, for ``calib``,
``distill``, ``reports``, benchmarks and tests (packages talk through public names). Writes go to
a temp file beside the destination and are renamed onto it, so an interrupted run never leaves a
truncated output that a later run would trust.

Example:
    >>> from mvbench import io
    >>> io.write_text(out / "table.csv", text)
    >>> doc = io.read_toml(config_path)   # InputError naming the file when missing or not TOML
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mvbench._atomic import atomic_path as atomic_path
from mvbench._atomic import current_umask as current_umask
from mvbench._atomic import file_mode as file_mode
from mvbench._atomic import save_npz as save_npz
from mvbench._atomic import write_bytes as write_bytes
from mvbench._atomic import write_text as write_text
from mvbench._digest import file_digest as file_digest
from mvbench.calibfiles._toml import load_toml as load_toml
from mvbench.calibfiles._toml import tomllib
from mvbench.errors import InputError

__all__ = ["TOMLDecodeError", "atomic_path", "current_umask", "file_digest", "file_mode", "load_toml", "parse_toml",
           "read_toml", "save_npz", "write_bytes", "write_text"]

#: what :func:`parse_toml` raises on text that is not TOML
TOMLDecodeError = tomllib.TOMLDecodeError


def parse_toml(text: str) -> dict[str, Any]:
    """TOML text to a dict (``tomllib.loads``; raises :data:`TOMLDecodeError`)."""
    return tomllib.loads(text)


def read_toml(path: str | os.PathLike, what: str = "file") -> dict[str, Any]:
    """Read a TOML file the user gave, with one-line errors.

    Args:
        path: the file.
        what: what the file is, for the message (``"config file"`` → "config file not found").

    Raises:
        InputError: the file is missing, unreadable or not valid TOML (message names the file).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} not found")
    try:
        return load_toml(path)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"invalid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read {what} ({exc})") from None
