"""anipose-style wide 3D CSV: one row per frame, per joint ``<joint>_x, _y, _z, _error, _ncams,
_score``, and ``fnum`` (the frame number), as anipose's ``pose-3d/*.csv`` (coordinates in the
calibration's units, mm here; ``_error`` the mean reprojection error in px over the cameras used,
``_ncams`` the cameras used, ``_score`` the 3D confidence). anipose's extra ``M_ij``/``center_i``
columns (its axis alignment) are not written; a reader ignores them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench import _atomic
from mvbench.errors import InputError

_FIELDS = ("x", "y", "z", "error", "ncams", "score")


def write_csv3d(
    path: str | Path,
    points: Float[np.ndarray, "frames joints 3"],
    names: Sequence[str],
    frame_index: Int[np.ndarray, " frames"],
    error: Float[np.ndarray, "frames joints"] | None = None,
    ncams: Int[np.ndarray, "frames joints"] | None = None,
    score: Float[np.ndarray, "frames joints"] | None = None,
) -> None:
    """Write ``points`` ``[T, J, 3]`` (and optional ``[T, J]`` error px, ncams, score) atomically."""
    import pandas as pd

    pts = np.asarray(points, dtype=np.float64)
    T, J, _ = pts.shape
    extra = {"error": error, "ncams": ncams, "score": score}
    cols = {}
    for j, n in enumerate(names):
        for k, ax in enumerate("xyz"):
            cols[f"{n}_{ax}"] = pts[:, j, k]
        for f in ("error", "ncams", "score"):
            a = extra[f]
            cols[f"{n}_{f}"] = np.full(T, np.nan) if a is None else np.asarray(a, dtype=np.float64)[:, j]
    cols["fnum"] = np.asarray(frame_index, dtype=np.int64)
    with _atomic.atomic_path(path) as tmp:
        pd.DataFrame(cols).to_csv(tmp, index=False, float_format="%.10g")


def read_csv3d(
    path: str | Path,
) -> tuple[Float[np.ndarray, "frames joints 3"], list[str], Int[np.ndarray, " frames"]]:
    """``(points [T, J, 3], joint names, frame_index)`` of an anipose-style 3D CSV.

    Raises:
        InputError: unreadable, or no ``<joint>_x/_y/_z`` column triplets.
    """
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001
        raise InputError(path, f"unreadable CSV ({type(exc).__name__}: {exc})") from None
    names = [c[:-2] for c in df.columns if c.endswith("_x") and f"{c[:-2]}_y" in df and f"{c[:-2]}_z" in df]
    if not names:
        raise InputError(path, "no <joint>_x, <joint>_y, <joint>_z columns (not an anipose 3D CSV)")
    pts = np.stack([df[[f"{n}_x", f"{n}_y", f"{n}_z"]].to_numpy(dtype=np.float64) for n in names], axis=1)
    fi = df["fnum"].to_numpy(dtype=np.int64) if "fnum" in df else np.arange(len(df), dtype=np.int64)
    return pts, names, fi
