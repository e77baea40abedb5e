"""Model sources registered under the ``mvbench.models`` entry-point group (how ``distill``'s
checkpoints and third-party models plug in), and checkpoint paths."""

from __future__ import annotations

from pathlib import Path

from mvbench.errors import InputError
from mvbench.sources import registry
from mvbench.sources.spec import parse_spec


def entry_point_source(text: str):
    """An existing path → entry point ``checkpoint`` called as ``factory(path)``;
    ``NAME[:TARGET][:key=value...]`` → entry point ``NAME`` called as ``factory(TARGET, **options)``
    (no ``TARGET``: ``factory(**options)``).

    Raises:
        InputError: no such entry point (the message lists the known specs), or its factory
            rejects the target or options.
    """
    eps = registry.registered_models()
    path = Path(text)
    if path.exists():  # before names: a run folder called `base` is the folder
        if "checkpoint" not in eps:
            raise InputError(path, f"is a path, but no 'checkpoint' model source is registered in "
                                   f"entry-point group {registry.ENTRY_POINT_GROUP} (is distill installed?)")
        return _load(eps["checkpoint"], text)(path)
    name = text.partition(":")[0]
    if name not in eps:
        raise InputError(None, f"unknown model spec {text!r}; known: {', '.join(registry.known_specs())}")
    spec = parse_spec(text)
    factory = _load(eps[name], text)
    args = [spec.target] if spec.target else []
    try:
        return factory(*args, **spec.options)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - a plug-in refusing its arguments is a bad spec for the user
        shown = ", ".join([repr(spec.target)] * bool(args) + [f"{k}=" for k in spec.options])
        raise InputError(None, f"model spec {text!r}: {name}({shown}) failed ({type(exc).__name__}: {exc})") from None


def _load(ep, spec: str):
    try:
        return ep.load()
    except Exception as exc:  # noqa: BLE001
        raise InputError(None, f"model spec {spec!r}: entry point {ep.value} failed to load "
                               f"({type(exc).__name__}: {exc})") from None
