"""File I/O that every package shares: atomic writes, TOML reading, content digests.

The public face of ``mvbench._atomic``, ``mvbench._toml`` and ``mvbench._digest``, for ``calib``,
``distill``, ``reports``, benchmarks and tests (packages talk through public names). Writes go to
a temp file beside the destination and are renamed onto it, so an interrupted run never leaves a
truncated output that a later run would trust.

Example:
    >>> from mvbench import io
    >>> io.write_text(out / "table.csv", text)
    >>> doc = io.read_toml(config_path)   # InputError naming the file when missing or not TOML
"""

from __future__ import annotations

from mvbench._atomic import atomic_path as atomic_path
from mvbench._atomic import current_umask as current_umask
from mvbench._atomic import file_mode as file_mode
from mvbench._atomic import save_npz as save_npz
from mvbench._atomic import write_bytes as write_bytes
from mvbench._atomic import write_text as write_text
from mvbench._digest import file_digest as file_digest
from mvbench._toml import TOMLDecodeError as TOMLDecodeError
from mvbench._toml import load_toml as load_toml
from mvbench._toml import parse_toml as parse_toml
from mvbench._toml import read_toml as read_toml

__all__ = [
    "TOMLDecodeError",
    "atomic_path",
    "current_umask",
    "file_digest",
    "file_mode",
    "load_toml",
    "parse_toml",
    "read_toml",
    "save_npz",
    "write_bytes",
    "write_text",
]
