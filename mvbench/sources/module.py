"""``module:pkg.mod:factory[:key=value...]``: any Python callable that builds a model source.

``pkg.mod`` is an importable module or a path to a ``.py`` file. Options are passed to the factory
as keyword arguments; values that parse as Python literals (numbers, booleans, quoted strings,
lists such as ``[1, 2]``) are passed as such, anything else as a string. Options may also be
separated by commas (``module:pkg.mod:factory:a=1,b=x``): a ``,`` followed by ``key=`` starts the
next option.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
import sys
from pathlib import Path

from mvbench.errors import InputError
from mvbench.sources.registry import register_source
from mvbench.sources.spec import Spec, parse_spec

_FORM = "module:pkg.mod:factory[:key=value...]"


def parse_module_spec(spec: str | Spec) -> tuple[str, str, dict]:
    """``module:pkg.mod:factory:a=1:b=x`` (or ``…:a=1,b=x``; the text, or its parsed :class:`Spec`)
    → ``("pkg.mod", "factory", {"a": 1, "b": "x"})``.

    Raises:
        InputError: no module or no factory.
    """
    if isinstance(spec, str):
        s = parse_spec(spec if spec.startswith("module:") else f"module:{spec}")
        text = spec
    else:
        s, text = spec, spec.text
    module, _, factory = s.target.rpartition(":")
    if not module or not factory:
        raise InputError(None, f"model spec {text!r} must be {_FORM}")
    options: dict = {}
    for key, text in s.options.items():
        first, *more = re.split(r",(?=\s*[A-Za-z_]\w*\s*=)", text)
        for k, v in [(key, first)] + [tuple(m.split("=", 1)) for m in more]:
            try:
                options[k.strip()] = ast.literal_eval(v.strip())
            except (ValueError, SyntaxError):
                options[k.strip()] = v.strip()
    return module, factory, options


def _import(module: str):
    if module.endswith(".py"):
        path = Path(module)
        if not path.is_file():
            raise InputError(path, "module file not found")
        name = f"_mvbench_model_{abs(hash(str(path.resolve())))}"
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    return importlib.import_module(module)


def load_module_source(spec: str | Spec):
    """Import the module, call ``factory(**options)`` and return what it gives.

    Raises:
        InputError: the module cannot be imported or has no such factory.
    """
    module, factory, options = parse_module_spec(spec)
    spec = spec if isinstance(spec, str) else spec.text
    try:
        mod = _import(module)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any import failure is a bad spec for the user
        raise InputError(
            None, f"model spec {spec!r}: cannot import {module} ({type(exc).__name__}: {exc})"
        ) from None
    fn = getattr(mod, factory, None)
    if not callable(fn):
        raise InputError(None, f"model spec {spec!r}: {module} has no callable {factory!r}")
    try:
        return fn(**options)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - a plug-in's factory failing is bad input for the user
        raise InputError(
            None,
            f"model spec {spec!r}: {factory}({', '.join(f'{k}=' for k in options)}) failed "
            f"({type(exc).__name__}: {exc})",
        ) from None


@register_source("module", form=_FORM)
def module_source(spec: Spec):
    """``module:pkg.mod:factory[...]`` → whatever ``factory(**options)`` returns."""
    return load_module_source(spec)


def absolute_module_spec(spec: str) -> str:
    """The same spec with a relative ``.py`` module path made absolute (so Dask workers, whose
    working directory may differ, import the same file)."""
    module, factory, _ = parse_module_spec(spec)
    if not module.endswith(".py") or Path(module).is_absolute():
        return spec
    rest = spec[len("module:") + len(module) :]
    return f"module:{Path(module).resolve()}{rest}"
