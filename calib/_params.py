"""The settings values of :func:`calib.calibrate` and :func:`calib.bundle_adjust`: a frozen
dataclass, or its defaults, with keyword overrides (as :func:`mvbench.triangulation.triangulate`)."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

P = TypeVar("P")


def resolve(cls: type[P], params: P | None, settings: dict[str, Any]) -> P:
    """``params`` (an instance of the frozen dataclass ``cls``; None: its defaults) with the fields
    named in ``settings`` replaced.

    Raises:
        TypeError: ``params`` is not a ``cls``, or a name in ``settings`` is not one of its fields.
    """
    if params is None:
        return cls(**settings)
    if not isinstance(params, cls):
        raise TypeError(f"params must be a {cls.__name__} (a setting is a keyword: name=...), got {params!r}")
    return dataclasses.replace(params, **settings) if settings else params
