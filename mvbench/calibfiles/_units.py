"""Length units of the calibration formats' ``[metadata]`` sections."""

from __future__ import annotations

from pathlib import Path


UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "meters": 1000.0, "metres": 1000.0, "millimeters": 1.0}


def unit_scale(units: str, path: Path) -> float:
    from mvbench.errors import InputError

    try:
        return UNIT_TO_MM[units.lower()]
    except KeyError:
        raise InputError(
            path, f"unknown units {units!r} in [metadata]; use one of {sorted(UNIT_TO_MM)}"
        ) from None
