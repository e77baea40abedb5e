"""Shared annotation types of the validation layer."""

from __future__ import annotations

from pathlib import Path

#: Where a problem is: a file path, a description such as ``"model X camera cam01"``, or None.
Where = str | Path | None
