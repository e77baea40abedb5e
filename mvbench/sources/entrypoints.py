"""Model sources registered under the ``mvbench.models`` entry-point group (how ``distill``'s
checkpoints and third-party models plug in), and checkpoint paths."""

from __future__ import annotations

from pathlib import Path

from mvbench.errors import InputError
from mvbench.sources import base


def load_entry_point_source(spec: str):
    """An existing path → entry point ``checkpoint`` called as ``factory(path)``; a bare name →
    entry point of that name called as ``factory()``.

    Raises:
        InputError: no such entry point (the message lists the known specs).
    """
    eps = base.registered_models()
    path = Path(spec)
    if path.exists():
        if "checkpoint" not in eps:
            raise InputError(path, f"is a path, but no 'checkpoint' model source is registered in "
                                   f"entry-point group {base.ENTRY_POINT_GROUP} (is distill installed?)")
        return _load(eps["checkpoint"], spec)(path)
    if spec in eps:
        return _load(eps[spec], spec)()
    raise InputError(None, f"unknown model spec {spec!r}; known: {', '.join(base.known_specs())}")


def _load(ep, spec: str):
    try:
        return ep.load()
    except Exception as exc:  # noqa: BLE001
        raise InputError(None, f"model spec {spec!r}: entry point {ep.value} failed to load "
                               f"({type(exc).__name__}: {exc})") from None
