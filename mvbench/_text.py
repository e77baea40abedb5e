"""Text for people: counts with their nouns."""

from __future__ import annotations


def count(n: int, noun: str, plural: str | None = None) -> str:
    """``"1 session"``, ``"16 sessions"``, ``count(2, "person", "people")`` → ``"2 people"``."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"
