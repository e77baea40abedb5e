"""The line a command prints before numba compiles its kernels (the first run on a machine waits
for the compiler; a silent half minute looks like a hang), and how it knows: numba's cache
indexes of each kernel family, read without compiling. The families are imported here, by the
CLI, so that no library module imports its users."""

from __future__ import annotations

from collections.abc import Sequence

import typer

COMPILE_NOTE = "compiling kernels (first run only, ~40 s)…"


def announce_compile(kinds: Sequence[str]) -> bool:
    """Say :data:`COMPILE_NOTE` on stderr when any of the kernel families ``kinds``
    (:func:`cold_kernels`) has no compiled copy on disk yet; returns whether it did."""
    cold = cold_kernels(kinds)
    if cold:
        typer.echo(f"{COMPILE_NOTE} [{', '.join(cold)}]", err=True)
    return bool(cold)


def is_compiled(dispatcher) -> bool:
    """Whether numba's on-disk cache holds a compiled version (for any signature) of ``dispatcher``
    (a ``cache=True`` function): a look at its cache index, no compiling. False when it cannot tell."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba's cache internals: any surprise means "cannot tell"
        return False


def cold_kernels(kinds: Sequence[str] = ("triangulation", "scores")) -> list[str]:
    """Which of the kernel families ``kinds`` numba will compile on first use in this process
    (``triangulation``: the robust triangulation; ``scores``: the per-recording metric passes;
    ``people``: the cross-view association), from their cache indexes; importing them first
    refreshes their caches (:func:`refresh_if_sources_changed`), so a stale cache counts as cold."""
    cold = []
    for kind in kinds:
        if kind == "triangulation":
            from mvbench.triangulation._kernels import _driver

            entries = [_driver.triangulate_points]
        elif kind == "scores":
            from mvbench.metrics.procrustes import _kernels as horn
            from mvbench.metrics.reprojection import counts_kernels

            counts = counts_kernels()
            entries = [counts.multiview_counts, counts.pck_hits, horn().pa_frames]
        elif kind == "people":
            from mvbench.people import _kernels as people

            entries = [people.associate_frames]
        else:
            raise ValueError(f"unknown kernel family {kind!r}")
        if not all(is_compiled(d) for d in entries):
            cold.append(kind)
    return cold
