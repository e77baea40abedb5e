"""A cohort's ``mvbench.toml``: the names a study uses, set once instead of on every command.

::

    # COHORT/mvbench.toml
    reference = "openpose"   # evaluate --reference (default: `source`, else "sapiens")
    source = "openpose"      # --source of triangulate, overlay and export (default: `reference`)
    subject = "smallest"     # the subject rule of every session without its own [people] subject
    layout = "body25"        # import openpose --layout
    baseline = "base"        # report --baseline

Every key is optional. A command looks for the file in the folder it is given (a cohort, a session
or a recording; ``report``: each results folder; ``import``: the ``--out`` cohort) and in the folders
above it, nearest first, and uses the first one found. An option given on the command line always
wins; without the file (or the key) the command keeps its own default. The format and the order of
precedence are described in ``docs/cli.md``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path

from mvbench.errors import InputError

FILENAME = "mvbench.toml"

#: the keys a ``mvbench.toml`` may hold, with what each sets
KEYS: dict[str, str] = {
    "reference": "the keypoint source triangulated into the 3D reference (evaluate --reference)",
    "source": "the keypoint source of triangulate, overlay and export (--source)",
    "subject": "the subject rule of sessions without their own [people] subject (--subject)",
    "layout": "the layout of imported OpenPose JSON (import openpose --layout)",
    "baseline": "the model the others are tested against (report --baseline)",
}
# a key unset falls back to its partner: one name is enough when the reference is the source worked on
_FALLBACK = {"reference": "source", "source": "reference"}


@dataclasses.dataclass(frozen=True)
class Settings:
    """The values of one ``mvbench.toml`` (``path`` None and no values when there is none)."""

    path: Path | None = None
    values: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def get(self, key: str) -> str | None:
        """The value of ``key`` (or of its partner, ``reference`` ↔ ``source``), None when unset."""
        found = self.origin(key)
        return None if found is None else self.values[found]

    def origin(self, key: str) -> str | None:
        """The key that gives ``key``'s value: ``key`` itself, its partner, or None when neither is set."""
        if key not in KEYS:
            raise KeyError(key)
        for k in (key, _FALLBACK.get(key)):
            if k in self.values:
                return k
        return None


def read_settings(path: str | os.PathLike) -> Settings:
    """Read and check one ``mvbench.toml``.

    Raises:
        InputError: not valid TOML, an unknown key, a value that is not a string, a source name
            that is not a plain name, or a subject rule that does not parse (naming the file).
    """
    from mvbench.io import read_toml

    path = Path(path)
    data = read_toml(path, "mvbench.toml")
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise InputError(path, f"unknown key {unknown[0]!r}; a mvbench.toml may set {', '.join(KEYS)}")
    for key, value in data.items():
        if not isinstance(value, str) or not value.strip():
            raise InputError(path, f"{key} must be a non-empty string, got {value!r}")
    for key in ("reference", "source"):
        if key in data:
            from mvbench.validation import check_name

            check_name(key, data[key], path)
    if "subject" in data:
        from mvbench.people import parse_subject

        parse_subject(data["subject"], path)
    return Settings(path, dict(data))


def find_settings(start: str | os.PathLike) -> Settings:
    """The ``mvbench.toml`` of ``start`` (a folder or a file in one) or of the nearest folder above
    it; an empty :class:`Settings` when there is none."""
    here = Path(start).resolve()
    if not here.is_dir():
        here = here.parent
    for folder in (here, *here.parents):
        candidate = folder / FILENAME
        if candidate.is_file():
            return read_settings(candidate)
    return Settings()


def fill_subject_rule(sessions, rule: str | None) -> None:
    """Give every session without its own ``[people] subject`` the cohort's rule ``rule``
    (nothing when ``rule`` is None); a session's own rule is kept."""
    if rule is None:
        return
    for session in sessions:
        if session.subject_rule is None:
            session.subject_rule = rule
