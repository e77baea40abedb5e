"""The one validation layer: every input the toolkit reads is checked here, where it is read.

Readers call these checks at load time (keypoint files in :mod:`mvbench.keypoints`, model outputs in
the evaluation harness, calibration files in :mod:`mvbench.calibfiles`, session and cohort trees in
:mod:`mvbench.cohort`), so ``mvbench validate`` and every other command accept and reject exactly
the same files. A check raises :class:`~mvbench.errors.InputError` whose message is one line: the
file (or model and camera), the field, what is wrong and how to fix it.

What is *not* an error: missing detections (NaN coordinates or confidence 0), missing cameras,
cameras with fewer frames. Those are normal in infant video and are handled where they are scored.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from mvbench.errors import InputError

# ---- names that become path components ------------------------------------------------------

_BAD_NAME = re.compile(r"[/\\\x00-\x1f]")


def check_name(kind: str, name, path) -> str:
    """A camera, subject, session, recording or source name used as one path component.

    Raises:
        InputError: empty, not a string, ``.``/``..``, a leading dot, or a path separator (a name like
            ``../sam3d-sim/cam02`` would read another source's file).
    """
    if not isinstance(name, str) or not name.strip():
        raise InputError(path, f"{kind} name {name!r} must be a non-empty string")
    if _BAD_NAME.search(name) or name.startswith(".") or name != name.strip():
        raise InputError(path, f"{kind} name {name!r} must be a plain name (no '/', '\\', leading '.', "
                               f"control characters or surrounding spaces): rename it, e.g. "
                               f"{re.sub(r'[^A-Za-z0-9_.+-]', '_', name.strip()).lstrip('._') or 'cam01'!r}")
    return name


# ---- keypoint files and model outputs ----------------------------------------------------------

_FLOAT_KINDS = "f"
_INT_KINDS = "iu"


def check_keypoint_arrays(arrays: dict, path) -> None:
    """dtype checks on a keypoint file's raw arrays, before anything is cast.

    ``keypoints`` / ``keypoints_3d`` / ``bbox`` must be floating point (an integer file would have
    truncated every confidence to 0 or 1; strings, complex numbers and objects are no coordinates);
    ``frame_index`` integers (or floats holding whole numbers); ``layout`` one string.
    """
    for key in ("keypoints", "keypoints_3d", "bbox"):
        a = arrays.get(key)
        if a is None:
            continue
        if a.dtype.kind not in _FLOAT_KINDS:
            hint = (" (integer keypoints truncate every confidence to 0 or 1)" if a.dtype.kind in _INT_KINDS
                    and key == "keypoints" else "")
            raise InputError(path, f"'{key}' has dtype {a.dtype}{hint}; write it as float32")
    fi = arrays.get("frame_index")
    if fi is not None:
        if fi.dtype.kind in _FLOAT_KINDS:
            bad = ~np.isfinite(fi) | (fi != np.round(fi))
            if np.any(bad):
                pos = int(np.argmax(bad))
                raise InputError(path, f"'frame_index' holds a non-integer frame number ({fi.reshape(-1)[pos]!r} "
                                       f"at position {pos}); frame numbers are whole video frames: write int64")
        elif fi.dtype.kind not in _INT_KINDS:
            raise InputError(path, f"'frame_index' has dtype {fi.dtype}; write it as int64")
    lay = arrays.get("layout")
    if lay is not None and (lay.dtype.kind not in "US" or lay.ndim != 0):
        raise InputError(path, f"'layout' must be one string (e.g. 'goliath308'), got dtype {lay.dtype} "
                               f"shape {lay.shape}")


def _layout_size(name: str, where) -> int:
    from mvbench.layouts import get_layout

    try:
        return len(get_layout(name))
    except KeyError as exc:  # the lookup's own message lists the known layouts
        known = str(exc.args[0]).split("known:", 1)[-1].strip() if exc.args else "?"
        raise InputError(where, f"unknown layout {name!r} (known: {known}); set 'layout' to one of them, "
                                f"or register the layout") from None


def check_keypoint_set(kp, where) -> None:
    """Shape, range and consistency of a :class:`~mvbench.keypoints.KeypointSet`.

    Args:
        kp: the set (from a file or a model source).
        where: the file path, or a description such as ``"model X camera cam01"``.

    Raises:
        InputError: the first problem found, naming ``where``, the field and the fix.
    """
    if not isinstance(kp.layout, str):
        raise InputError(where, f"'layout' must be a layout name, got {type(kp.layout).__name__}")
    J = _layout_size(kp.layout, where)
    k = np.asarray(kp.keypoints)
    if k.dtype.kind not in _FLOAT_KINDS:
        raise InputError(where, f"'keypoints' has dtype {k.dtype}; must be float (x px, y px, confidence)")
    if k.ndim != 3 or k.shape[2] != 3:
        raise InputError(where, f"'keypoints' must be (T, J, 3) = x px, y px, confidence; got shape {k.shape}")
    if k.shape[1] != J:
        raise InputError(where, f"layout {kp.layout} has {J} keypoints but 'keypoints' has {k.shape[1]}: "
                                f"set 'layout' to the model's own layout")
    fi = np.asarray(kp.frame_index)
    if fi.ndim != 1 or fi.shape[0] != k.shape[0]:
        raise InputError(where, f"'frame_index' must be ({k.shape[0]},), one entry per frame; got shape {fi.shape}")
    if fi.dtype.kind not in _INT_KINDS:
        raise InputError(where, f"'frame_index' has dtype {fi.dtype}; must be int64 frame numbers")
    if fi.size and fi.min() < 0:
        raise InputError(where, f"'frame_index' has a negative frame number ({int(fi.min())}); frames count from 0")
    if fi.size > 1:
        step = np.diff(fi)
        if np.any(step <= 0):
            bad = int(np.argmax(step <= 0))
            raise InputError(where, f"'frame_index' is not strictly increasing at position {bad + 1} "
                                    f"({fi[bad]} → {fi[bad + 1]}): one row per video frame, in order")
    if np.any(np.isinf(k)):
        raise InputError(where, "'keypoints' holds infinite values; write NaN for a missing detection")
    xy_nan = np.isnan(k[..., 0]) | np.isnan(k[..., 1])
    conf = k[..., 2]
    if np.any(np.isnan(conf) & ~xy_nan):
        n = int(np.sum(np.isnan(conf) & ~xy_nan))
        raise InputError(where, f"'keypoints' has NaN confidence on {n} detection(s) with finite x/y; "
                                f"use confidence 0 (or NaN x/y) for a missing detection")
    c = conf[np.isfinite(conf)]
    if c.size and (c.min() < 0 or c.max() > 1):
        raise InputError(where, f"'keypoints' confidence outside [0, 1] (range {c.min():.3g}…{c.max():.3g}); "
                                f"rescale scores to [0, 1]")
    for name, width in (("keypoints_3d", 3), ("bbox", None)):
        a = getattr(kp, name, None)
        if a is None:
            continue
        a = np.asarray(a)
        if a.dtype.kind not in _FLOAT_KINDS:
            raise InputError(where, f"'{name}' has dtype {a.dtype}; must be float")
        want = (k.shape[0], J, 3) if width else (k.shape[0], 4)
        if a.ndim < 1 or a.shape[0] != k.shape[0]:
            raise InputError(where, f"'{name}' has {a.shape[0] if a.ndim else 0} frames but 'keypoints' has {k.shape[0]}")
        if a.shape != want:
            raise InputError(where, f"'{name}' must be {want}, got {a.shape}")
        if np.any(np.isinf(a)):
            raise InputError(where, f"'{name}' holds infinite values; write NaN where missing")


def check_model_output(out, label: str, camera: str):
    """What a model source's ``predict`` returned for one camera: ``None`` (no output) or a valid
    :class:`~mvbench.keypoints.KeypointSet`.

    Raises:
        InputError: naming the model and the camera (the harness reports it and counts the camera
            as unusable, so one bad plug-in never aborts the run).
    """
    from mvbench.keypoints import KeypointSet

    where = f"model {label} camera {camera}"
    if out is None:
        return None
    if not isinstance(out, KeypointSet):
        raise InputError(where, f"predict() returned {type(out).__module__}.{type(out).__name__}, not a "
                                f"mvbench.KeypointSet(keypoints, frame_index, layout)")
    check_keypoint_set(out, where)
    return out


def disjoint_cameras(frame_indices: list) -> list[int]:
    """Positions of cameras whose frames share no frame number with any other camera (``None``
    entries and empty cameras are ignored; with fewer than two cameras holding frames: none).

    Such a camera cannot be triangulated with the others and would silently count as misses.
    """
    present = [(i, np.asarray(f)) for i, f in enumerate(frame_indices) if f is not None and len(f)]
    if len(present) < 2:
        return []
    allf = np.concatenate([f for _, f in present])
    uniq, counts = np.unique(allf, return_counts=True)
    shared = uniq[counts > 1]  # each camera's frame_index is strictly increasing: a count > 1 is shared
    return [i for i, f in present if not np.isin(f, shared).any()]


# ---- calibration files -------------------------------------------------------------------------

def _numbers(value, shape: tuple, field: str, where) -> np.ndarray:
    if isinstance(value, str) or isinstance(value, bool):
        raise InputError(where, f"{field} must be numbers of shape {shape}, got {value!r}")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(where, f"{field} must be numbers of shape {shape}, got {value!r}") from None
    if shape and a.shape != shape:
        raise InputError(where, f"{field} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(where, f"{field} holds NaN or infinite values: {a.tolist()}")
    return a


def check_image_size(value, where, field: str = "size") -> tuple[int, int]:
    """``[width, height]`` as two positive whole numbers (``"1920x1080"`` is refused, not parsed)."""
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or any(isinstance(v, (bool, str)) or not isinstance(v, (int, float)) for v in value)):
        raise InputError(where, f"{field} must be [width, height] in px, e.g. [1920, 1080]; got {value!r}")
    if any(not math.isfinite(v) or v <= 0 or v != int(v) for v in value):
        raise InputError(where, f"{field} must be two positive whole numbers of px, got {list(value)}")
    return int(value[0]), int(value[1])


def check_intrinsics(K, where, field: str = "matrix") -> np.ndarray:
    """A 3×3 pinhole matrix: finite, fx and fy > 0, last row [0, 0, 1]."""
    K = _numbers(K, (3, 3), field, where)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(where, f"{field} focal lengths must be > 0 px, got fx = {K[0, 0]:g}, fy = {K[1, 1]:g}")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise InputError(where, f"{field} must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    return K


def check_rotation(R, where, field: str = "rotation", tol: float = 1e-4) -> np.ndarray:
    """A Rodrigues vector (3) or a proper rotation matrix (3×3: orthonormal, determinant +1; ``tol``
    allows matrices written with 6 decimals)."""
    a = _numbers(R, (), field, where)
    if a.shape == (3,):
        return a
    if a.shape != (3, 3):
        raise InputError(where, f"{field} must be a Rodrigues vector [rx, ry, rz] or a 3×3 matrix, got shape {a.shape}")
    err = float(np.abs(a.T @ a - np.eye(3)).max())
    if err > tol or np.linalg.det(a) < 0:
        raise InputError(where, f"{field} is not a rotation matrix (|RᵀR − I| = {err:.2g}, det = "
                                f"{np.linalg.det(a):.4g}); re-export it, or give the Rodrigues vector")
    return a


def check_distortion(dist, where, field: str = "distortions") -> np.ndarray:
    a = _numbers(dist, (), field, where).reshape(-1)
    if a.size not in (4, 5, 8):
        raise InputError(where, f"{field} must have 4, 5 or 8 terms (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {a.size}")
    return a


# Camera centres of a real rig lie between a few cm and some tens of metres apart.
RIG_SPREAD_MM = (20.0, 100_000.0)


def _spread(centres: np.ndarray) -> float:
    """The largest distance between camera centres (one camera: its distance from the origin)."""
    if len(centres) > 1:
        return float(np.max(np.linalg.norm(centres[:, None] - centres[None], axis=-1)))
    return float(np.linalg.norm(centres[0]))


def infer_translation_units(centres: np.ndarray, where) -> str:
    """The units of a calibration that states none (aniposelib writes no ``units`` line): "mm" or
    "m", whichever alone puts the camera centres a plausible distance apart
    (:data:`RIG_SPREAD_MM`). A rig plausible both ways (or neither) is refused with the fix; the
    choice is reported on stderr so the user can make it explicit.
    """
    import sys

    spread = _spread(centres)
    if spread == 0.0:  # an intrinsics-only rig: no translations for the units to scale
        return "mm"
    lo, hi = RIG_SPREAD_MM
    fits = [u for u, scale in (("mm", 1.0), ("m", 1000.0)) if lo <= spread * scale <= hi]
    if len(fits) != 1:
        raise InputError(where, "[metadata] has no 'units' and the translations fit "
                                f"{'both mm and m' if fits else 'neither mm nor m'}: add units = \"mm\" (or \"m\")")
    print(f"mvbench: warning: {where}: [metadata] has no 'units'; translations read as {fits[0]} "
          f"(cameras {spread * (1.0 if fits[0] == 'mm' else 1000.0) / 1000:.2f} m apart): add "
          f"units = \"{fits[0]}\" to say so", file=sys.stderr)
    return fits[0]


def check_rig_scale(rig, units: str, where) -> None:
    """Plausibility of the translations' units: the largest distance between camera centres (or of
    a single camera from the origin), in mm, must lie within :data:`RIG_SPREAD_MM`. A rig given in
    metres but labelled mm has its cameras a few mm apart; mm labelled metres, kilometres."""
    spread = _spread(np.stack([c.center for c in rig.cameras]))
    if spread == 0.0:  # an intrinsics-only rig: no extrinsics to judge
        return
    lo, hi = RIG_SPREAD_MM
    if spread < lo:
        raise InputError(where, f"[metadata] units = {units!r} puts the cameras only {spread:.3g} mm apart; the "
                                f"translations look like metres: set units = \"m\"")
    if spread > hi:
        raise InputError(where, f"[metadata] units = {units!r} puts the cameras {spread / 1e6:.3g} km apart; the "
                                f"translations look like millimetres: set units = \"mm\"")


def check_camera_section(name: str, sec: dict, path) -> dict:
    """One camera section of a TOML calibration (anipose or Pose2Sim): field by field.

    Returns:
        ``dict(name, size, K, dist, R, t, fisheye)`` with arrays (translation in the file's units).
    """
    where = path
    missing = [k for k in ("matrix", "distortions", "rotation", "translation") if k not in sec]
    if missing:
        raise InputError(where, f"section [{name}] lacks {', '.join(missing)}")
    fisheye = sec.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise InputError(where, f"section [{name}] fisheye must be true or false, got {fisheye!r}")
    if fisheye and len(np.asarray(sec["distortions"]).reshape(-1)) != 4:
        raise InputError(where, f"section [{name}] is a fisheye camera: distortions must be its 4 terms (k1 k2 k3 k4)")
    cam_name = check_name("camera", str(sec.get("name", name)), where)
    size = check_image_size(sec["size"], where, f"[{name}] size") if "size" in sec else (0, 0)
    return dict(
        name=cam_name,
        size=size,
        K=check_intrinsics(sec["matrix"], where, f"[{name}] matrix"),
        dist=check_distortion(sec["distortions"], where, f"[{name}] distortions"),
        R=check_rotation(sec["rotation"], where, f"[{name}] rotation"),
        t=_numbers(sec["translation"], (3,), f"[{name}] translation", where),
        fisheye=fisheye,
    )


def check_camera(cam, where) -> None:
    """The same checks on a built :class:`~mvbench.camera.Camera` (formats without TOML sections)."""
    check_name("camera", cam.name, where)
    if cam.size != (0, 0):
        check_image_size(list(cam.size), where, f"camera {cam.name} size")
    check_intrinsics(cam.K, where, f"camera {cam.name} K")
    check_distortion(cam.dist, where, f"camera {cam.name} dist")
    check_rotation(cam.R, where, f"camera {cam.name} R")
    _numbers(cam.t, (3,), f"camera {cam.name} T", where)


# ---- sessions and cohort trees -------------------------------------------------------------------

def check_session_fields(data: dict, toml_path: Path) -> None:
    """``session.toml``: cameras a non-empty list of unique plain names; subject and session plain
    names; fps a positive number; calibration a file inside the session folder."""
    cams = data.get("cameras")
    if not isinstance(cams, list) or not cams or not all(isinstance(c, str) for c in cams):
        raise InputError(toml_path, "'cameras' must be a non-empty list of camera names, e.g. [\"cam01\", \"cam02\"]")
    for c in cams:
        check_name("camera", c, toml_path)
    dup = sorted({c for c in cams if cams.count(c) > 1})
    if dup:
        raise InputError(toml_path, f"'cameras' lists {', '.join(dup)} more than once")
    for key in ("subject", "session"):
        if key in data:
            check_name(key, data[key] if isinstance(data[key], str) else str(data[key]), toml_path)
    if "fps" in data:
        fps = data["fps"]
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
            raise InputError(toml_path, f"'fps' must be a positive number, got {fps!r}")
    calib = data.get("calibration", "calibration.toml")
    if not isinstance(calib, str) or not calib:
        raise InputError(toml_path, f"'calibration' must be a file name, got {calib!r}")
    target = (toml_path.parent / calib).resolve()
    if toml_path.parent.resolve() not in target.parents:
        raise InputError(toml_path, f"'calibration' = {calib!r} points outside the session folder; "
                                    f"put the calibration file in {toml_path.parent}")


def looks_like_session(folder: Path) -> bool:
    """A folder holding a calibration file or a recording (``<rec>/keypoints`` or ``<rec>/videos``)."""
    if (folder / "calibration.toml").is_file():
        return True
    try:
        return any(p.is_dir() and ((p / "keypoints").is_dir() or (p / "videos").is_dir()) for p in folder.iterdir())
    except OSError:
        return False


def cohort_tree_problems(root: Path, sessions: list) -> list[tuple[str, str]]:
    """Structural faults of a cohort tree, as ``(path, problem)``.

    - a ``<subject>/<session>`` folder that holds recordings or a calibration but no ``session.toml``
      (it would silently drop out of every table);
    - two ``session.toml`` that claim the same subject and session (they would be merged into one).
    """
    problems = []
    have = {s.path.resolve() for s in sessions}
    for folder in sorted(p for p in root.glob("*/*") if p.is_dir()):
        if any(part.startswith(".") for part in folder.relative_to(root).parts):
            continue
        if folder.resolve() not in have and looks_like_session(folder):
            problems.append((str(folder / "session.toml"),
                             "missing: this folder holds recordings but no session.toml, so it would be "
                             "left out; add session.toml (subject, session, cameras, calibration)"))
    claims: dict = {}
    for s in sessions:
        claims.setdefault((s.subject, s.name), []).append(s.path)
    for (subject, session), paths in claims.items():
        for p in paths[1:]:
            problems.append((str(p / "session.toml"),
                             f"claims subject {subject!r} session {session!r}, as {paths[0] / 'session.toml'} "
                             f"does; give each session folder its own subject/session"))
    return problems


def check_source_present(cohort, source: str, option: str = "--reference") -> None:
    """``source`` must be a keypoint source of at least one recording (a typo otherwise gives
    tables with nothing in them)."""
    check_name("source", source, None)
    seen = set()
    for rec in cohort.recordings:
        srcs = rec.sources()
        if source in srcs:
            return
        seen.update(srcs)
    raise InputError(None, f"{option} {source!r} is a keypoint source of no recording in {cohort.path} "
                           f"(sources there: {', '.join(sorted(seen)) or 'none'})")
