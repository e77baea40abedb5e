"""Settings values with keyword overrides: :func:`mvbench.triangulation.triangulate`,
:func:`calib.calibrate` and :func:`calib.bundle_adjust` take a frozen settings dataclass, or its
defaults, with any of its fields replaced by keyword (``triangulate(rig, kp, method="dlt")``)."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

P = TypeVar("P")


def resolve(
    cls: type[P], params: P | None, settings: dict[str, Any], hint: str = "a setting is a keyword: name=..."
) -> P:
    """``params`` (an instance of the frozen dataclass ``cls``; None: its defaults) with the fields
    named in ``settings`` replaced.

    Raises:
        TypeError: ``params`` is not a ``cls``, or a name in ``settings`` is not one of its fields.
    """
    if params is None:
        return cls(**settings)
    if not isinstance(params, cls):
        raise TypeError(f"params must be a {cls.__name__} ({hint}), got {params!r}")
    return dataclasses.replace(params, **settings) if settings else params
