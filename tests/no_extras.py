"""Run pytest as the README's install would, without the optional extras: ``python tests/no_extras.py
[pytest arguments]``.

The extras' modules (ezc3d and PyTables of ``interop``, torch of ``torch``, the benchmarks' aniposelib
and zarr) and the Pose2Sim demo data are hidden from this process: importing them raises
``ModuleNotFoundError``, ``importlib.util.find_spec`` finds nothing and ``importlib.metadata`` knows no
such distribution, as in an environment that never installed them. ``tests/test_extras_skip.py``
runs the tests that need them this way and checks that each skips and says why.
"""

from __future__ import annotations

import importlib.abc
import importlib.metadata
import importlib.util
import sys

#: top-level modules hidden, and the distributions that install them
HIDDEN = {
    "ezc3d": "ezc3d",
    "tables": "tables",
    "torch": "torch",
    "aniposelib": "aniposelib",
    "zarr": "zarr",
    "Pose2Sim": "pose2sim",
}


class _Hide(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in HIDDEN:
            raise ModuleNotFoundError(
                f"No module named {name!r} (hidden: not installed without the extras)", name=name
            )
        return None


def hide() -> None:
    """Hide :data:`HIDDEN` from imports, ``find_spec`` and ``importlib.metadata`` in this process."""
    if any(name.split(".")[0] in HIDDEN for name in sys.modules):
        raise RuntimeError("an optional module is imported already; hide() must come first")
    sys.meta_path.insert(0, _Hide())
    find_spec, distribution = importlib.util.find_spec, importlib.metadata.distribution
    dists = {d.lower() for d in HIDDEN.values()}

    def hidden_find_spec(name, package=None):
        if name.split(".")[0] in HIDDEN:
            return None
        return find_spec(name, package)

    def hidden_distribution(name):
        if name.lower() in dists:
            raise importlib.metadata.PackageNotFoundError(name)
        return distribution(name)

    importlib.util.find_spec = hidden_find_spec
    importlib.metadata.distribution = hidden_distribution
    importlib.metadata.version = lambda name: hidden_distribution(name).version


if __name__ == "__main__":
    hide()
    import pytest

    sys.exit(pytest.main(sys.argv[1:]))
