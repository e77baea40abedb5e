"""Checks of names that become path components, keypoint files and model outputs."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Int

from mvbench.errors import InputError
from mvbench.validation._types import Where

if TYPE_CHECKING:
    from mvbench.keypoints import KeypointSet


_BAD_NAME = re.compile(r"[/\\\x00-\x1f]")


def check_name(kind: str, name: object, path: Where) -> str:
    """A camera, subject, session, recording or source name used as one path component.

    Raises:
        InputError: empty, not a string, ``.``/``..``, a leading dot, or a path separator (a name like
            ``../sam3d-sim/cam02`` would read another source's file).
    """
    if not isinstance(name, str) or not name.strip():
        raise InputError(path, f"{kind} name {name!r} must be a non-empty string")
    if _BAD_NAME.search(name) or name.startswith(".") or name != name.strip():
        raise InputError(
            path,
            f"{kind} name {name!r} must be a plain name (no '/', '\\', leading '.', "
            f"control characters or surrounding spaces): rename it, e.g. "
            f"{re.sub(r'[^A-Za-z0-9_.+-]', '_', name.strip()).lstrip('._') or 'cam01'!r}",
        )
    return name


# ---- keypoint files and model outputs ----------------------------------------------------------

_FLOAT_KINDS = "f"
_INT_KINDS = "iu"


def check_keypoint_arrays(arrays: Mapping[str, np.ndarray], path: Where) -> None:
    """dtype checks on a keypoint file's raw arrays, before anything is cast.

    ``keypoints`` / ``keypoints_3d`` / ``bbox`` must be floating point (an integer file would have
    truncated every confidence to 0 or 1; strings, complex numbers and objects are no coordinates);
    ``frame_index`` integers (or floats holding whole numbers); ``layout`` one string.
    """
    pid = arrays.get("person_id")
    if pid is not None and pid.dtype.kind not in _INT_KINDS:
        raise InputError(path, f"'person_id' has dtype {pid.dtype}; write it as int64 (−1 = none)")
    for key in ("keypoints", "keypoints_3d", "bbox"):
        a = arrays.get(key)
        if a is None:
            continue
        if a.dtype.kind not in _FLOAT_KINDS:
            hint = (
                " (integer keypoints truncate every confidence to 0 or 1)"
                if a.dtype.kind in _INT_KINDS and key == "keypoints"
                else ""
            )
            raise InputError(path, f"'{key}' has dtype {a.dtype}{hint}; write it as float32")
    fi = arrays.get("frame_index")
    if fi is not None:
        if fi.dtype.kind in _FLOAT_KINDS:
            bad = ~np.isfinite(fi) | (fi != np.round(fi))
            if np.any(bad):
                pos = int(np.argmax(bad))
                raise InputError(
                    path,
                    f"'frame_index' holds a non-integer frame number ({float(fi.reshape(-1)[pos]):g} "
                    f"at position {pos}); frame numbers are whole video frames: write int64",
                )
        elif fi.dtype.kind not in _INT_KINDS:
            raise InputError(path, f"'frame_index' has dtype {fi.dtype}; write it as int64")
    lay = arrays.get("layout")
    if lay is not None and (lay.dtype.kind not in "US" or lay.ndim != 0):
        raise InputError(
            path, f"'layout' must be one string (e.g. 'goliath308'), got dtype {lay.dtype} shape {lay.shape}"
        )


def check_row_counts(shapes: Mapping[str, tuple[int, ...]], path: Where) -> None:
    """Rows of a keypoint file's members (their shapes, before any row is read) against
    ``keypoints``': the same refusals (the same message builders) as :func:`check_keypoint_set` gives
    the whole file, so a read of a few frames (``evaluate``'s sampled ones) refuses what ``validate`` refuses."""
    k = shapes["keypoints"]
    T = k[0] if len(k) else 0
    fi = shapes["frame_index"]
    if len(fi) != 1 or fi[0] != T:
        raise InputError(path, _frame_index_shape(T, fi))
    for name in ("keypoints_3d", "bbox"):
        if name in shapes:
            n = shapes[name][0] if len(shapes[name]) else 0
            if n != T:
                raise InputError(path, _row_count(name, n, T))
    if "person_id" in shapes and len(k) == 4 and tuple(shapes["person_id"]) != tuple(k[:2]):
        raise InputError(path, _person_id_shape(k[:2], shapes["person_id"]))


def _frame_index_shape(T: int, shape) -> str:
    return f"'frame_index' must be ({T},), one entry per frame; got shape {tuple(shape)}"


def _row_count(name: str, n: int, T: int) -> str:
    return f"'{name}' has {n} frames but 'keypoints' has {T}"


def _person_id_shape(want, shape) -> str:
    return (
        f"'person_id' must be {tuple(int(v) for v in want)}, one id per frame and person slot of "
        f"'keypoints'; got {tuple(shape)}"
    )


def _layout_size(name: str, where: Where) -> int:
    from mvbench.layouts import get_layout

    try:
        return len(get_layout(name))
    except KeyError as exc:  # the lookup's own message lists the known layouts
        known = str(exc.args[0]).split("known:", 1)[-1].strip() if exc.args else "?"
        raise InputError(
            where,
            f"unknown layout {name!r} (known: {known}); set 'layout' to one of them, or register the layout",
        ) from None


MAX_PEOPLE = (
    32  # person slots per frame beyond which a file is refused (a detector gone wild, or the wrong axis)
)


def check_keypoint_set(kp: KeypointSet, where: Where) -> None:
    """Shape, range and consistency of a :class:`~mvbench.keypoints.KeypointSet`, in either form
    (one person ``[T, J, 3]`` or several ``[T, P, J, 3]``).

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
    if k.ndim not in (3, 4) or k.shape[-1] != 3:
        raise InputError(
            where,
            f"'keypoints' must be (T, J, 3) = x px, y px, confidence (or (T, P, J, 3) for "
            f"several people); got shape {k.shape}",
        )
    multi = k.ndim == 4
    if k.shape[-2] != J:
        raise InputError(
            where,
            f"layout {kp.layout} has {J} keypoints but 'keypoints' has {k.shape[-2]}: "
            f"set 'layout' to the model's own layout",
        )
    fi = np.asarray(kp.frame_index)
    if fi.ndim != 1 or fi.shape[0] != k.shape[0]:
        raise InputError(where, _frame_index_shape(k.shape[0], fi.shape))
    if fi.dtype.kind not in _INT_KINDS:
        raise InputError(where, f"'frame_index' has dtype {fi.dtype}; must be int64 frame numbers")
    if fi.size and fi.min() < 0:
        raise InputError(
            where, f"'frame_index' has a negative frame number ({int(fi.min())}); frames count from 0"
        )
    if fi.size > 1:
        step = np.diff(fi)
        if np.any(step <= 0):
            bad = int(np.argmax(step <= 0))
            raise InputError(
                where,
                f"'frame_index' is not strictly increasing at position {bad + 1} "
                f"({fi[bad]} → {fi[bad + 1]}): one row per video frame, in order",
            )
    if np.any(np.isinf(k)):
        raise InputError(where, "'keypoints' holds infinite values; write NaN for a missing detection")
    xy_nan = np.isnan(k[..., 0]) | np.isnan(k[..., 1])
    conf = k[..., 2]
    if np.any(np.isnan(conf) & ~xy_nan):
        n = int(np.sum(np.isnan(conf) & ~xy_nan))
        raise InputError(
            where,
            f"'keypoints' has NaN confidence on {n} detection(s) with finite x/y; "
            f"use confidence 0 (or NaN x/y) for a missing detection",
        )
    c = conf[np.isfinite(conf)]
    if c.size and (c.min() < 0 or c.max() > 1):
        raise InputError(
            where,
            f"'keypoints' confidence outside [0, 1] (range {c.min():.3g}…{c.max():.3g}); "
            f"rescale scores to [0, 1]",
        )
    if multi:
        _check_people(kp, k, fi, where)
    lead = k.shape[:-2]  # (T,) or (T, P)
    for name, width in (("keypoints_3d", 3), ("bbox", None)):
        a = getattr(kp, name, None)
        if a is None:
            continue
        a = np.asarray(a)
        if a.dtype.kind not in _FLOAT_KINDS:
            raise InputError(where, f"'{name}' has dtype {a.dtype}; must be float")
        want = lead + ((J, 3) if width else (4,))
        if a.ndim < 1 or a.shape[0] != k.shape[0]:
            raise InputError(where, _row_count(name, a.shape[0] if a.ndim else 0, k.shape[0]))
        if a.shape != want:
            people = f" ({lead[1]} people per frame, as 'keypoints')" if multi else ""
            raise InputError(where, f"'{name}' must be {want}{people}, got {a.shape}")
        if np.any(np.isinf(a)):
            raise InputError(where, f"'{name}' holds infinite values; write NaN where missing")


def _check_people(kp: KeypointSet, k: np.ndarray, fi: np.ndarray, where: Where) -> None:
    """The several-people form: a sane number of person slots and a ``person_id`` that fits."""
    T, P = k.shape[:2]
    present = (np.nan_to_num(k[..., 2]) > 0).any(-1)  # [T, P] slots holding someone
    if P > MAX_PEOPLE:
        counts = present.sum(-1)
        t = int(np.argmax(counts)) if T else 0
        raise InputError(
            where,
            f"frame {int(fi[t]) if T else 0} holds {int(counts[t]) if T else 0} people and the file "
            f"{P} person slots (at most {MAX_PEOPLE}): filter the detections (score, size) "
            f"before writing them",
        )
    pid = kp.person_id
    if pid is None:
        return
    pid = np.asarray(pid)
    if pid.dtype.kind not in _INT_KINDS:
        raise InputError(where, f"'person_id' has dtype {pid.dtype}; must be int64 ids (−1 = none)")
    if pid.shape != (T, P):
        raise InputError(where, _person_id_shape((T, P), pid.shape))
    if np.any(pid < -1):
        t, p = np.argwhere(pid < -1)[0]
        raise InputError(where, f"'person_id' {int(pid[t, p])} at frame {int(fi[t])}: ids are ≥ 0, −1 = none")
    srt = np.sort(pid, axis=-1)
    dup = ((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0)).any(-1)
    if dup.any():
        t = int(np.argmax(dup))
        raise InputError(
            where,
            f"'person_id' repeats an id within frame {int(fi[t])} ({pid[t].tolist()}): one id per person",
        )


def disjoint_cameras(frame_indices: Sequence[Int[np.ndarray, " frames"] | None]) -> list[int]:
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


def outside_image(keypoints: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``[..., J]`` True where a detection (confidence > 0, finite) lies outside a ``(W, H)`` image
    (pixel centres 0 … W−1, so the image spans −0.5 … W−0.5). In the file's own dtype, no copy:
    it runs over every frame of every file ``evaluate`` scores."""
    k = np.asarray(keypoints)
    x, y, c = k[..., 0], k[..., 1], k[..., 2]
    with np.errstate(invalid="ignore"):  # NaN compares False: a NaN confidence or coordinate is no detection
        out = (c > 0) & ((x < -0.5) | (x > size[0] - 0.5) | (y < -0.5) | (y > size[1] - 0.5))
    if out.any():
        out &= np.isfinite(x) & np.isfinite(y)
    return out
