"""Model-source kinds by name: what the ``KIND`` of a ``--model KIND:...`` spec builds.

A kind is a factory ``(Spec) -> ModelSource`` registered under its name::

    @register_source("trc", form="trc:PATTERN[:up=y][:layout=NAME][:units=m]")
    def trc_source(spec: Spec) -> TrcSource:
        ...

The factory gets the whole :class:`~mvbench.sources.spec.Spec` (kind, target, options and the text,
which its error messages name), so one factory may serve several kinds (``onnx``, ``torch``).

The built-in kinds register themselves in their own modules, listed in :data:`BUILTIN` and imported
the first time a spec of that kind is resolved: importing :mod:`mvbench.sources` stays light and
never imports :mod:`mvbench.models`, which registers ``onnx`` and ``torch`` itself.

Plug-ins (``distill``'s heads, a lab's own models) register as entry points of the group
:data:`ENTRY_POINT_GROUP` instead, each a plain callable: ``NAME[:TARGET][:key=value...]`` calls
entry point ``NAME`` as ``factory(TARGET, **options)`` (``factory(**options)`` without a target;
option values are strings), and an existing filesystem path ``P`` calls ``checkpoint(P)``. A
registered kind wins over an entry point of the same name.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mvbench.errors import InputError
from mvbench.sources.spec import Spec, parse_spec

if TYPE_CHECKING:
    from mvbench.sources.base import ModelSource

ENTRY_POINT_GROUP = "mvbench.models"

#: kind → the module that registers it (imported on first use)
BUILTIN: dict[str, str] = {
    "keypoints": "mvbench.sources.keypoints",
    "module": "mvbench.sources.module",
    "trc": "mvbench.sources.trc",
    "onnx": "mvbench.models.source",
    "torch": "mvbench.models.source",
}


@dataclasses.dataclass(frozen=True)
class SourceKind:
    """A registered kind.

    Attributes:
        factory: ``factory(spec) -> ModelSource``; raises :class:`~mvbench.errors.InputError`
            naming ``spec.text`` for a bad spec.
        form: the spec's form for help and error messages (``trc:PATTERN[:up=y]...``).
        flags: bare words the kind accepts as options (:func:`~mvbench.sources.spec.parse_spec`).
    """

    factory: Callable[[Spec], Any]
    form: str
    flags: tuple[str, ...] = ()


SOURCES: dict[str, SourceKind] = {}


def register_source(kind: str, *, form: str, flags: Iterable[str] = ()) -> Callable:
    """Decorator: make ``kind:...`` specs build their source with the decorated factory.

    Args:
        kind: the spec prefix (letters, digits, ``_``).
        form: the spec's form, e.g. ``"trc:PATTERN[:up=y][:layout=NAME][:units=m]"``.
        flags: bare words accepted as options (``("rgb", "bgr")``).
    """

    def deco(factory: Callable[[Spec], ModelSource]) -> Callable[[Spec], ModelSource]:
        SOURCES[kind] = SourceKind(factory, form, tuple(flags))
        return factory

    return deco


def source_kind(kind: str) -> SourceKind | None:
    """The registered kind of that name (importing its built-in module first), or None."""
    if kind not in SOURCES and kind in BUILTIN:
        importlib.import_module(BUILTIN[kind])
    return SOURCES.get(kind)


def registered_models() -> dict:
    """Entry points of group :data:`ENTRY_POINT_GROUP`, by name."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def kinds() -> list[str]:
    """Every name a spec may start with: the registered kinds, then the entry points."""
    own = sorted(set(BUILTIN) | set(SOURCES))
    return own + sorted(set(registered_models()) - set(own))


def known_specs() -> list[str]:
    """Human-readable list of what a spec may be (for error messages)."""
    for module in dict.fromkeys(BUILTIN.values()):
        importlib.import_module(module)
    names = sorted(set(registered_models()) - set(SOURCES))
    return [k.form for k in SOURCES.values()] + ["PATH (checkpoint)"] + names


def build(text: str) -> Any:
    """The source a spec (without its ``NAME=`` label) names, as its factory returns it.

    Raises:
        InputError: the spec names nothing known (the message lists what is), or is malformed.
    """
    kind = source_kind(text.partition(":")[0])
    if kind is not None:
        return kind.factory(parse_spec(text, kind.flags))
    return entry_point_source(text)


# ---- entry points: how distill's checkpoints and third-party models plug in ----------------------


def entry_point_source(text: str):
    """An existing path → entry point ``checkpoint`` called as ``factory(path)``;
    ``NAME[:TARGET][:key=value...]`` → entry point ``NAME`` called as ``factory(TARGET, **options)``
    (no ``TARGET``: ``factory(**options)``).

    Raises:
        InputError: no such entry point (the message lists the known specs), or its factory
            rejects the target or options.
    """
    eps = registered_models()
    path = Path(text)
    if path.exists():  # before names: a run folder called `base` is the folder
        if "checkpoint" not in eps:
            raise InputError(
                path,
                f"is a path, but no 'checkpoint' model source is registered in "
                f"entry-point group {ENTRY_POINT_GROUP} (is distill installed?)",
            )
        return _load(eps["checkpoint"], text)(path)
    name = text.partition(":")[0]
    if name not in eps:
        raise InputError(None, f"unknown model spec {text!r}; known: {', '.join(known_specs())}")
    spec = parse_spec(text)
    factory = _load(eps[name], text)
    args = [spec.target] if spec.target else []
    try:
        return factory(*args, **spec.options)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - a plug-in refusing its arguments is a bad spec for the user
        shown = ", ".join([repr(spec.target)] * bool(args) + [f"{k}=" for k in spec.options])
        raise InputError(
            None, f"model spec {text!r}: {name}({shown}) failed ({type(exc).__name__}: {exc})"
        ) from None


def _load(ep, spec: str):
    try:
        return ep.load()
    except Exception as exc:  # noqa: BLE001
        raise InputError(
            None, f"model spec {spec!r}: entry point {ep.value} failed to load ({type(exc).__name__}: {exc})"
        ) from None
