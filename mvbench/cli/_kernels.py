"""The line a command prints before numba compiles its kernels (the first run on a machine waits
for the compiler; a silent half minute looks like a hang)."""

from __future__ import annotations

from collections.abc import Sequence

import typer

COMPILE_NOTE = "compiling kernels (first run only, ~40 s)…"


def announce_compile(kinds: Sequence[str]) -> bool:
    """Say :data:`COMPILE_NOTE` on stderr when any of the kernel families ``kinds``
    (:func:`mvbench._numba_cache.cold_kernels`) has no compiled copy on disk yet;
    returns whether it did."""
    from mvbench._numba_cache import cold_kernels

    cold = cold_kernels(kinds)
    if cold:
        typer.echo(f"{COMPILE_NOTE} [{', '.join(cold)}]", err=True)
    return bool(cold)
