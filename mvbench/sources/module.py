"""``module:pkg.mod:factory[:key=value,…]``: any Python callable that builds a model source.

``pkg.mod`` is an importable module or a path to a ``.py`` file. Options are passed to the factory
as keyword arguments; values that parse as Python literals (numbers, booleans, quoted strings,
lists such as ``[1, 2]``) are passed as such, anything else as a string.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
import sys
from pathlib import Path

from mvbench.errors import InputError


def parse_module_spec(spec: str) -> tuple[str, str, dict]:
    """``module:pkg.mod:factory:a=1,b=x`` → ``("pkg.mod", "factory", {"a": 1, "b": "x"})``."""
    rest = spec[len("module:"):] if spec.startswith("module:") else spec
    parts = rest.split(":")
    options: dict = {}
    if len(parts) >= 3 and "=" in parts[-1]:
        for item in filter(None, re.split(r",(?=\s*[A-Za-z_]\w*=)", parts.pop())):
            key, sep, value = item.partition("=")
            if not sep or not key.strip().isidentifier():
                raise InputError(None, f"model spec {spec!r}: option {item!r} is not key=value")
            try:
                options[key.strip()] = ast.literal_eval(value)
            except (ValueError, SyntaxError):
                options[key.strip()] = value
    if len(parts) < 2 or not parts[-1] or not parts[0]:
        raise InputError(None, f"model spec {spec!r} must be module:pkg.mod:factory[:key=value,...]")
    factory = parts.pop()
    return ":".join(parts), factory, options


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


def load_module_source(spec: str):
    """Import the module, call ``factory(**options)`` and return what it gives.

    Raises:
        InputError: the module cannot be imported or has no such factory.
    """
    module, factory, options = parse_module_spec(spec)
    try:
        mod = _import(module)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any import failure is a bad spec for the user
        raise InputError(None, f"model spec {spec!r}: cannot import {module} ({type(exc).__name__}: {exc})") from None
    fn = getattr(mod, factory, None)
    if not callable(fn):
        raise InputError(None, f"model spec {spec!r}: {module} has no callable {factory!r}")
    try:
        return fn(**options)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - a plug-in's factory failing is bad input for the user
        raise InputError(None, f"model spec {spec!r}: {factory}({', '.join(f'{k}=' for k in options)}) failed "
                               f"({type(exc).__name__}: {exc})") from None


def absolute_module_spec(spec: str) -> str:
    """The same spec with a relative ``.py`` module path made absolute (so Dask workers, whose
    working directory may differ, import the same file)."""
    module, factory, _ = parse_module_spec(spec)
    if not module.endswith(".py") or Path(module).is_absolute():
        return spec
    rest = spec[len("module:") + len(module):]
    return f"module:{Path(module).resolve()}{rest}"
