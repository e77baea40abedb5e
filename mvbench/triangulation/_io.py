"""Triangulation files (``<recording>/triangulated/<source>.npz``), written atomically.

| key          | dtype, shape        | meaning                                         |
| ------------ | ------------------- | ----------------------------------------------- |
| ``points``   | float64 (T, J, 3)   | world mm, NaN where not triangulated            |
| ``weights``  | float32 (C, T, J)   | final per-camera weights                        |
| ``confidence`` | float32 (T, J)    | Σw²/Σw                                          |
| ``n_cameras``| int16 (T, J)        | usable detections per point                     |
| ``frame_index`` | int64 (T,)       | frame numbers in the recording                  |
| ``layout``   | str                 | keypoint layout                                 |
| ``cameras``  | str (C,)            | camera names, in the order of ``weights``       |
| ``method``, ``sigma_mm``, ``conf_gate``, ``refine`` | scalars | how it was made         |
| ``sigma_px`` | float (C,) | the refinement's pixel scale per camera (NaN without) |
| ``refine_iters``, ``solve``, ``stride`` | scalars | refinement rounds (0 without), DLT form, frame stride |
| ``settings`` | str | one line naming the method and all its settings (``mvbench triangulate`` compares it) |
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from jaxtyping import Int

from mvbench import _atomic
from mvbench.errors import InputError
from mvbench.triangulation._params import TriangulationParams
from mvbench.triangulation._triangulate import Triangulation

_REQUIRED = ("points", "weights", "confidence", "n_cameras", "frame_index", "layout", "cameras")


def write_triangulation(
    path: str | Path,
    tri: Triangulation,
    frame_index: Int[np.ndarray, " frames"],
    layout: str,
    cameras: Sequence[str],
    params: TriangulationParams | None = None,
    **meta: Any,
) -> None:
    """Write a :class:`Triangulation` atomically.

    Args:
        path: destination ``.npz``.
        tri: the triangulation (``points [T, J, 3]``).
        frame_index: ``[T]`` frame numbers.
        layout: layout name.
        cameras: the C camera names.
        params: the settings ``tri`` was made with, written first as
            :meth:`TriangulationParams.to_meta` of ``tri.sigma_px`` (NaN per camera without it).
        **meta: further scalar metadata (``stride``, ``settings``, ...); without ``params``,
            ``method``, ``sigma_mm``, ``conf_gate``, ``refine`` are expected here.
    """
    if params is not None:
        sig = tri.sigma_px if tri.sigma_px is not None else np.full(len(cameras), np.nan)
        made = params.to_meta(sig)
        both = sorted(set(made) & set(meta))
        if both:
            raise TypeError(f"{', '.join(both)} given both by params and as metadata")
        meta = {**made, **meta}
    T = tri.points.shape[0]
    fi = np.asarray(frame_index, dtype=np.int64)
    if fi.shape != (T,):
        raise ValueError(f"frame_index must be ({T},), got {fi.shape}")
    arrays = dict(
        points=np.asarray(tri.points, dtype=np.float64),
        weights=np.asarray(tri.weights, dtype=np.float32),
        confidence=np.asarray(tri.confidence, dtype=np.float32),
        n_cameras=np.asarray(tri.n_cameras, dtype=np.int16),
        frame_index=fi,
        layout=np.array(str(layout)),
        cameras=np.array([str(c) for c in cameras]),
    )
    for k, v in meta.items():
        arrays[k] = np.array(v)
    _atomic.save_npz(path, **arrays)


def read_triangulation(path: str | Path) -> tuple[Triangulation, dict[str, Any]]:
    """Read a triangulation file.

    Returns:
        ``(Triangulation, meta)`` where meta holds ``frame_index``, ``layout``, ``cameras`` (list)
        and any scalar metadata (``method``, ``sigma_mm``, ``conf_gate``, ``refine``).

    Raises:
        InputError: missing, unreadable or malformed file (naming it).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "triangulation file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _REQUIRED if k not in z.files]
            if missing:
                raise InputError(path, f"missing key(s) {', '.join(missing)}")
            data = {k: z[k] for k in z.files}
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise InputError(path, f"unreadable triangulation file ({type(exc).__name__}: {exc})") from None
    pts = np.asarray(data.pop("points"), dtype=np.float64)
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise InputError(path, f"'points' must be (T, J, 3), got {pts.shape}")
    tri = Triangulation(
        points=pts,
        weights=np.asarray(data.pop("weights"), dtype=np.float64),
        confidence=np.asarray(data.pop("confidence"), dtype=np.float64),
        n_cameras=np.asarray(data.pop("n_cameras"), dtype=np.int64),
        n_failed=int(np.isnan(pts).any(axis=-1).sum()),
    )
    if tri.weights.shape[1:] != pts.shape[:2] or tri.confidence.shape != pts.shape[:2]:
        raise InputError(path, "'weights'/'confidence' shapes do not match 'points'")
    meta = {
        "frame_index": np.asarray(data.pop("frame_index"), dtype=np.int64),
        "layout": str(data.pop("layout")),
        "cameras": [str(c) for c in data.pop("cameras")],
    }
    for k, v in data.items():
        meta[k] = v.item() if v.ndim == 0 else v
    if meta["frame_index"].shape != (pts.shape[0],):
        raise InputError(path, "'frame_index' length does not match 'points'")
    return tri, meta
