"""TRC files (OpenSim's marker format) and the axis conventions of 3D exports.

Written as OpenSim and Pose2Sim read them: tab-separated; line 1 ``PathFileType 4 (X/Y/Z) NAME``;
lines 2–3 ``DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame
OrigNumFrames`` and their values; line 4 ``Frame# Time`` and the marker names (each over three
columns); line 5 ``X1 Y1 Z1 X2 …``; a blank line; then one row per frame. A missing coordinate is an
empty field. ``Frame#`` counts from 1 and ``OrigDataStartFrame`` is the first frame's number in the
recording (as Pose2Sim writes), so a frame's number in the recording is
``OrigDataStartFrame + Frame# − 1``; ``Time`` is that number / ``DataRate``.

Axes (:func:`to_axes`): ``up="z"`` keeps the rig's world frame; ``up="y"`` is the Y-up convention of
Pose2Sim and OpenSim models, ``(X, Y, Z)_out = (y, z, x)_world`` — the world's +Z (up, for a rig
calibrated on a floor board) becomes +Y, a rotation (no mirror), the same as Pose2Sim's ``zup2yup``.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench import _atomic
from mvbench.errors import InputError

UNIT_PER_MM = {"mm": 1.0, "cm": 0.1, "m": 1e-3}
_AXES = {"z": (0, 1, 2), "y": (1, 2, 0)}  # output column k takes world axis _AXES[up][k]


def to_axes(points: Float[np.ndarray, "*batch 3"], up: str) -> Float[np.ndarray, "*batch 3"]:
    """World ``[..., 3]`` → the export convention ``up`` (``"z"``: as is, ``"y"``: Y-up)."""
    if up not in _AXES:
        raise InputError(None, f"--up must be one of {sorted(_AXES)}, got {up!r}")
    return np.asarray(points)[..., list(_AXES[up])]


def from_axes(points: Float[np.ndarray, "*batch 3"], up: str) -> Float[np.ndarray, "*batch 3"]:
    """Inverse of :func:`to_axes`."""
    if up not in _AXES:
        raise InputError(None, f"up must be one of {sorted(_AXES)}, got {up!r}")
    return np.asarray(points)[..., list(np.argsort(_AXES[up]))]


def unit_scale(units: str, path: str | Path | None = None) -> float:
    """Factor from mm to ``units``."""
    try:
        return UNIT_PER_MM[units.lower()]
    except KeyError:
        raise InputError(path, f"unknown units {units!r}; use one of {sorted(UNIT_PER_MM)}") from None


@dataclasses.dataclass
class MarkerData:
    """3D markers: ``points`` ``[T, M, 3]`` in ``units`` (NaN = missing), names, frame numbers, rate."""

    points: Float[np.ndarray, "frames markers 3"]
    names: list[str]
    frame_index: Int[np.ndarray, " frames"]
    rate: float
    units: str = "m"


def write_trc(path: str | Path, data: MarkerData) -> None:
    """Write a TRC file atomically (see the module docstring)."""
    pts = np.asarray(data.points, dtype=np.float64)
    T, M, _ = pts.shape
    fi = np.asarray(data.frame_index, dtype=np.int64)
    start = int(fi[0]) if T else 0
    head = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{data.rate:g}\t{data.rate:g}\t{T}\t{M}\t{data.units}\t{data.rate:g}\t{start}\t{T}",
        "Frame#\tTime\t" + "\t\t\t".join(data.names) + "\t\t",
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(M)),
        "",
    ]
    body = np.empty((T, 2 + 3 * M), dtype=object)
    body[:, 0] = (fi - start + 1).astype(str)
    body[:, 1] = np.char.mod("%.6f", fi / data.rate)
    flat = pts.reshape(T, 3 * M)
    body[:, 2:] = np.where(np.isfinite(flat), np.char.mod("%.10g", np.nan_to_num(flat)), "")
    lines = ["\t".join(row) for row in body]
    _atomic.write_text(path, "\n".join(head + lines) + "\n")


def read_trc(path: str | Path) -> MarkerData:
    """Read a TRC file (empty or NaN fields are missing).

    Raises:
        InputError: not a TRC file or a malformed header / row.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(path, f"unreadable ({exc})") from None
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputError(path, "not a TRC file (no PathFileType header)")
    keys, vals = lines[1].split("\t"), lines[2].split("\t")
    meta = dict(zip((k.strip() for k in keys), (v.strip() for v in vals)))
    try:
        rate = float(meta.get("DataRate") or meta.get("CameraRate"))
        start = int(float(meta.get("OrigDataStartFrame", 1) or 1))
    except (TypeError, ValueError):
        raise InputError(path, "header lacks a numeric DataRate") from None
    units = meta.get("Units", "m")
    names = [n.strip() for n in lines[3].split("\t")[2:] if n.strip()]
    rows = [ln for ln in lines[5:] if ln.strip()]
    if not rows:
        return MarkerData(np.zeros((0, len(names), 3)), names, np.zeros(0, np.int64), rate, units)
    width = 2 + 3 * len(names)
    text = "\n".join("\t".join((ln.split("\t") + [""] * width)[:width]) for ln in rows)
    try:
        table = np.genfromtxt(
            io.StringIO(text), delimiter="\t", dtype=np.float64, missing_values="", filling_values=np.nan
        )
    except ValueError as exc:
        raise InputError(path, f"malformed data rows ({exc})") from None
    table = np.atleast_2d(table)
    frames = table[:, 0]
    if not np.isfinite(frames).all():
        raise InputError(path, "a data row has no Frame# number")
    fi = frames.astype(np.int64) + start - 1
    return MarkerData(table[:, 2:].reshape(len(table), len(names), 3), names, fi, rate, units)
