"""The sessions' calibrations, parsed once: a TOML calibration's cameras cached by its content.

Parsing an 8-camera TOML calibration (and checking every field) takes a few milliseconds, paid per
session by every run. Here the parsed cameras of the session (in its camera order) are kept in
``CACHE/rigs/<key>.npz``, ``key`` a hash of the file's bytes and the session's camera list, so a
changed file is read anew and never served stale. Only single-file TOML calibrations (anipose,
Pose2Sim) are cached: what they hold is fully determined by their bytes. The cameras come back
exactly as read (the same arrays bit for bit; a camera read from a rotation vector keeps it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mvbench import _atomic, _digest
from mvbench._npz import NpzMembers

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Session

RIG_CACHE_VERSION = 1


def session_rig(session: Session, cache_dir: Path | None) -> Rig:
    """``session.rig()``, from ``cache_dir/rigs`` where the calibration is a TOML file cached there
    (else read and, when it can be, cached).

    Raises:
        InputError: as :meth:`mvbench.cohort.Session.rig` (an unreadable or invalid calibration).
    """
    path = session.calibration_path
    if cache_dir is None or path.suffix.lower() != ".toml":
        return session.rig()
    try:
        data = path.read_bytes()
    except OSError:
        return session.rig()  # reports the missing / unreadable file
    name = _digest.key(f"rig-v{RIG_CACHE_VERSION}|", _digest.key(data), json.dumps(list(session.cameras)))
    where = Path(cache_dir) / "rigs" / f"{name}.npz"
    if where.exists():
        rig = _read(where)
        if rig is not None and rig.names == list(session.cameras):
            return rig
    rig = session.rig()
    _write(where, rig)
    return rig


def _write(path: Path, rig: Rig) -> None:
    try:
        meta = json.dumps(rig.metadata, sort_keys=True)
    except (TypeError, ValueError):
        return  # metadata JSON cannot hold (e.g. TOML dates): not cached, read each time
    cams = rig.cameras
    dist = np.zeros((len(cams), 8))
    for i, c in enumerate(cams):
        dist[i, :c.dist.size] = c.dist
    rvec = [getattr(c, "_rvec", None) for c in cams]
    try:
        _atomic.save_npz(path, compressed=False, names=np.array([c.name for c in cams]),
                         size=np.array([c.size for c in cams], dtype=np.int64), K=np.stack([c.K for c in cams]),
                         dist=dist, dist_terms=np.array([c.dist.size for c in cams], dtype=np.int64),
                         R=np.stack([c.R for c in cams]), t=np.stack([c.t for c in cams]),
                         rvec=np.stack([np.zeros(3) if r is None else r for r in rvec]),
                         has_rvec=np.array([r is not None for r in rvec]),
                         fisheye=np.array([c.fisheye for c in cams]), metadata=np.array(meta))
    except OSError:
        pass  # a read-only cache folder: the rig is simply read each time


def _read(path: Path) -> Rig | None:
    from mvbench.camera import Camera, Rig

    try:
        with NpzMembers(path) as z:
            a = {n: z.read(n) for n in z.names}
        cams = [Camera(name=str(a["names"][i]), size=tuple(int(v) for v in a["size"][i]), K=a["K"][i],
                       dist=a["dist"][i, :int(a["dist_terms"][i])],
                       R=a["rvec"][i] if a["has_rvec"][i] else a["R"][i], t=a["t"][i], fisheye=bool(a["fisheye"][i]))
                for i in range(len(a["names"]))]
        return Rig(cams, metadata=json.loads(str(a["metadata"])))
    except Exception:  # noqa: BLE001 - an unreadable cache entry is simply read anew
        return None
