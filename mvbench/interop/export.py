"""A recording's triangulation → TRC, C3D or anipose-style CSV (``mvbench export``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mvbench.errors import InputError
from mvbench.interop.trc import MarkerData, to_axes, unit_scale

if TYPE_CHECKING:
    from mvbench.cohort import Recording

FORMATS = ("trc", "c3d", "csv")


def triangulation_path(rec_path: Path, source: str, explicit: Path | None = None) -> Path:
    """``<recording>/triangulated/<source>.npz``, or the one settings-keyed ``<source>*.npz`` there."""
    if explicit is not None:
        return Path(explicit)
    folder = Path(rec_path) / "triangulated"
    plain = folder / f"{source}.npz"
    if plain.exists():
        return plain
    cands = sorted(folder.glob(f"{source}*.npz")) if folder.is_dir() else []
    if len(cands) == 1:
        return cands[0]
    if cands:
        raise InputError(
            folder,
            f"several triangulations of {source} ({', '.join(p.name for p in cands)}); "
            "choose one with --triangulation",
        )
    raise InputError(plain, f"no triangulation of source {source}: run mvbench triangulate first")


def export_recording(
    rec: Recording,
    source: str,
    fmt: str,
    out: str | Path,
    up: str = "z",
    units: str | None = None,
    triangulation: Path | None = None,
    keep_empty: bool = False,
) -> dict[str, Any]:
    """Write ``rec``'s triangulation of ``source`` as ``fmt`` to ``out``.

    Args:
        rec: a :class:`~mvbench.cohort.Recording`.
        fmt: ``trc`` (metres by default), ``c3d`` (mm by default) or ``csv`` (anipose-style, mm, in
            the world frame whatever ``up`` says: anipose reads its own frame).
        up: ``z`` (world frame as calibrated) or ``y`` (Y-up, see :mod:`mvbench.interop.trc`).
        keep_empty: also write keypoints that are missing in every frame.

    Returns:
        ``{"path", "frames", "markers", "dropped"}`` (dropped: keypoints never triangulated).
    """
    from mvbench.layouts import get_layout
    from mvbench.triangulation import read_triangulation

    if fmt not in FORMATS:
        raise InputError(None, f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    path = triangulation_path(rec.path, source, triangulation)
    tri, meta = read_triangulation(path)
    lay = get_layout(meta["layout"])
    pts = tri.points  # [T, J, 3] world mm
    keep = np.isfinite(pts).all(-1).any(0) if not keep_empty else np.ones(pts.shape[1], bool)
    names = [lay.marker_names[j] for j in np.flatnonzero(keep)]
    fps = float(rec.session.fps)
    fi = meta["frame_index"]
    if fmt == "csv":
        from mvbench.interop.csv3d import write_csv3d

        err = _reprojection_error(rec, source, meta, tri)
        sel = np.flatnonzero(keep)
        write_csv3d(
            out,
            pts[:, sel],
            [lay.keypoints[j] for j in sel],
            fi,
            error=err[:, sel],
            ncams=tri.n_cameras[:, sel],
            score=tri.confidence[:, sel],
        )
    else:
        units = units or ("m" if fmt == "trc" else "mm")
        data = MarkerData(to_axes(pts[:, keep], up) * unit_scale(units), names, fi, fps, units)
        if fmt == "trc":
            from mvbench.interop.trc import write_trc

            write_trc(out, data)
        else:
            from mvbench.interop.c3d import write_c3d

            write_c3d(out, data)
    return {
        "path": Path(out),
        "frames": len(fi),
        "markers": int(keep.sum()),
        "dropped": [lay.keypoints[j] for j in np.flatnonzero(~keep)],
        "triangulation": path,
    }


def _reprojection_error(rec, source, meta, tri) -> np.ndarray:
    """``[T, J]`` mean reprojection error (px) over the cameras whose final weight is > 0."""
    from mvbench.evaluate.sampling import stack_cameras
    from mvbench.metrics import reprojection_errors

    from mvbench.people import select_subject

    rig = rec.session.rig().subset(meta["cameras"])
    sets = [rec.load(source, c) if rec.keypoint_path(source, c).exists() else None for c in meta["cameras"]]
    if "subject_slot" in meta:  # several people: the subject's detections, as the triangulation chose them
        sets = select_subject(
            sets, np.asarray(meta["identity_frame_index"]), np.asarray(meta["subject_slot"])
        )
    kp2d, _ = stack_cameras(sets, meta["frame_index"], meta["layout"])
    err = reprojection_errors(rig, tri.points, kp2d)  # [C, T, J]
    used = (np.nan_to_num(tri.weights) > 0) & np.isfinite(err)
    with np.errstate(invalid="ignore"):
        return np.where(used.any(0), np.where(used, err, 0.0).sum(0) / np.maximum(used.sum(0), 1), np.nan)
