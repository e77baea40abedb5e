"""Tokens from a user factory: ``module:pkg.mod:factory`` → ``factory()`` returns a function
``fn(recording, camera, frame_index [T], bbox [T, 4]) -> [T, D]`` (or an object with ``tokens``).

A function with an ``augment`` parameter also receives the loader's photometric draw per frame
(``augment=[Photometric | None, ...]``, :mod:`distill.augment`) and applies it to the crop it reads
(:func:`distill.augment.apply_photometric`) before its backbone."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError

if TYPE_CHECKING:
    from distill.augment import Photometric
    from mvbench.cohort import Recording


class CallableFeatures:
    """Wrap a user function as a feature source (its output shape is checked on every call)."""

    fixed_crop = False

    def __init__(self, fn, token_dim: int, name: str = "callable"):
        self._fn = getattr(fn, "tokens", fn)
        if not callable(self._fn):
            raise InputError(None, f"feature factory gave {type(fn).__name__}, not a callable")
        self.token_dim = int(token_dim)
        self.name = name
        import inspect

        try:
            self.takes_augment = "augment" in inspect.signature(self._fn).parameters
        except (TypeError, ValueError):
            self.takes_augment = False

    def tokens(
        self,
        recording: Recording,
        camera: str,
        frame_index: Int[np.ndarray, " T"],
        bbox: Float[np.ndarray, "T 4"],
        augment: Photometric | None = None,
    ) -> np.ndarray:
        kw = (
            {"augment": list(augment) if augment is not None else [None] * len(frame_index)}
            if self.takes_augment
            else {}
        )
        out = np.asarray(
            self._fn(recording, camera, np.asarray(frame_index), np.asarray(bbox), **kw), np.float32
        )
        if out.shape != (len(frame_index), self.token_dim):
            raise InputError(
                None,
                f"feature function {self.name} returned {out.shape}, expected "
                f"({len(frame_index)}, {self.token_dim})",
            )
        return out


def load_callable(spec: str, token_dim: int) -> CallableFeatures:
    """``module:pkg.mod:factory[:k=v]`` → :class:`CallableFeatures` (via mvbench's module specs)."""
    from mvbench.sources.module import load_module_source

    made = load_module_source(spec)
    dim = int(getattr(made, "token_dim", token_dim))
    return CallableFeatures(made, dim, name=spec)
