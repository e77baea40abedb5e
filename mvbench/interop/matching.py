"""Matching other tools' camera folders/files to calibration camera names."""

from __future__ import annotations

import re
from pathlib import Path

from mvbench.errors import InputError

_INT = re.compile(r"\d+")


def _number(name: str) -> int | None:
    found = _INT.findall(name)
    return int(found[-1]) if found else None


def natural_key(name: str) -> list[int | str]:
    """Sort key that orders ``cam2`` before ``cam10``."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def match_cameras(
    names: list[str],
    calibration_names: list[str],
    where: str | Path | None = None,
) -> tuple[dict[str, str], str]:
    """Map each of ``names`` (e.g. ``cam1_json``) to a calibration camera (e.g. ``cam_01``).

    Rule: an exact name match for all; else by the last number in the names when every name has a
    distinct number and each number is a calibration camera's; else by sorted (natural) order when
    the counts agree and the names do not carry numbers that say otherwise.

    Returns:
        ``({name: calibration name}, rule)`` with rule ``"name"``, ``"number"`` or ``"order"``.

    Raises:
        InputError: no rule applies, or both sides are numbered and the numbers contradict each
            other (``cam04_json`` where the calibration has ``cam01``–``cam03``: matching those "by
            order" would put one camera's 2D on another's calibration); naming ``where``.
    """
    if all(n in calibration_names for n in names):
        return {n: n for n in names}, "name"
    nums = {n: _number(n) for n in names}
    cal = {_number(c): c for c in calibration_names}
    if (
        None not in nums.values()
        and len(set(nums.values())) == len(names)
        and None not in cal
        and len(cal) == len(calibration_names)
        and all(v in cal for v in nums.values())
    ):
        return {n: cal[nums[n]] for n in names}, "number"
    numbered = (
        None not in nums.values()
        and len(set(nums.values())) == len(names)
        and None not in cal
        and len(cal) == len(calibration_names)
    )
    if numbered and len(names) == len(calibration_names):  # where "by order" would have mapped them
        odd = sorted((n for n in names if nums[n] not in cal), key=natural_key)
        raise InputError(
            where,
            f"the camera numbers contradict the calibration: {', '.join(odd)} "
            f"{'has' if len(odd) == 1 else 'have'} no camera of that number among "
            f"{calibration_names}; rename them so that their numbers are the "
            f"calibration cameras'",
        )
    if len(names) == len(calibration_names):
        a, b = sorted(names, key=natural_key), sorted(calibration_names, key=natural_key)
        return dict(zip(a, b)), "order"
    raise InputError(
        where,
        f"cannot match cameras {sorted(names, key=natural_key)} to the calibration's "
        f"{calibration_names}: neither their numbers nor their counts agree",
    )
