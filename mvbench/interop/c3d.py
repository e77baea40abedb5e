"""C3D through ezc3d (the ``interop`` extra): write and read 3D markers (:class:`MarkerData`).

Points are stored in ``POINT:UNITS`` (``mm`` by default, C3D's usual unit); missing markers have
NaN coordinates (ezc3d writes the residual −1 for them, which readers treat as invalid). The
first frame's number in the recording is ``TRIAL:ACTUAL_START_FIELD`` (1-based in C3D: recording
frame 0 is field 1). C3D frames are contiguous, so gaps in the numbering are written as frames
with every marker missing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvbench import _atomic
from mvbench.errors import InputError
from mvbench.interop.trc import MarkerData


def _ezc3d(path):
    try:
        import ezc3d
    except ModuleNotFoundError:
        raise InputError(
            path, "C3D needs ezc3d: pip install ezc3d (or pip install 'mvbench[interop]')"
        ) from None
    return ezc3d


def write_c3d(path: str | Path, data: MarkerData) -> None:
    """Write ``data`` as a C3D file atomically."""
    ezc3d = _ezc3d(path)
    fi = np.asarray(data.frame_index, dtype=np.int64)
    M = len(data.names)
    # C3D frames are contiguous: frames missing from the recording's numbering become all-NaN frames
    T = int(fi[-1] - fi[0] + 1) if fi.size else 0
    pts = np.full((T, M, 3), np.nan)
    if fi.size:
        pts[fi - fi[0]] = np.asarray(data.points, dtype=np.float64)
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(data.rate)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(data.names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [data.units]
    arr = np.ones((4, M, T))
    arr[:3] = np.transpose(pts, (2, 1, 0))
    c3d["data"]["points"] = arr
    start = int(data.frame_index[0]) + 1 if T else 1
    c3d.add_parameter("TRIAL", "ACTUAL_START_FIELD", [start & 0xFFFF, start >> 16])
    with _atomic.atomic_path(path, suffix=".c3d") as tmp:  # ezc3d picks the format from the name
        c3d.write(str(tmp))


def read_c3d(path: str | Path) -> MarkerData:
    """Read the 3D points of a C3D file (NaN where missing)."""
    ezc3d = _ezc3d(path)
    path = Path(path)
    if not path.exists():
        raise InputError(path, "C3D file not found")
    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:  # noqa: BLE001
        raise InputError(path, f"unreadable C3D ({exc})") from None
    p = c["parameters"]["POINT"]
    pts = np.transpose(np.asarray(c["data"]["points"])[:3], (2, 1, 0)).astype(np.float64)
    names = [str(n).strip() for n in p["LABELS"]["value"]]
    units = str(p["UNITS"]["value"][0]).strip() if p.get("UNITS", {}).get("value") else "mm"
    rate = float(np.asarray(p["RATE"]["value"]).reshape(-1)[0])
    first = int(c["header"]["points"]["first_frame"])
    trial = c["parameters"].get("TRIAL", {})
    if "ACTUAL_START_FIELD" in trial:
        lo, hi = (list(np.asarray(trial["ACTUAL_START_FIELD"]["value"]).reshape(-1)) + [0, 0])[:2]
        first = int(lo) + (int(hi) << 16) - 1
    return MarkerData(pts, names, first + np.arange(pts.shape[0], dtype=np.int64), rate, units)
