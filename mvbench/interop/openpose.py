"""OpenPose JSON (one file per frame and camera), as OpenPose, Pose2Sim and RTMPose/rtmlib tools
write it.

``{"people": [{"pose_keypoints_2d": [x, y, c] * J, "face_keypoints_2d": [...],
"hand_left_keypoints_2d": [...], "hand_right_keypoints_2d": [...]}, ...]}``; a layout's
``openpose_parts`` say which arrays, concatenated, make its keypoints (default the pose array only;
hands are 21 points, the face 70, the pose the rest). A person may instead carry ``keypoints``
(``[[x, y], ...]``) and ``keypoint_scores`` (``[J]``), as mmpose/rtmlib tools write.

Reading rules:

- ``(0, 0, 0)`` or any confidence ≤ 0 is a missing keypoint: NaN coordinates, confidence 0;
  confidences above 1 (some RTMPose scores) are clipped to 1 and counted.
- An empty ``people`` list, ``{}`` person entries and people whose arrays are empty are frames with
  nothing (all NaN); a frame file that is absent is a frame that is absent.
- The frame number is the last integer in the file name (``cam01.0012.json``,
  ``vid_000000000012_keypoints.json`` → 12); gaps stay gaps in ``frame_index``.
- Several people in a frame (``docs/import.md``, "Several people"): every one is kept
  (:mod:`mvbench.interop.people`): a camera whose frames ever hold two or more people is read in
  the several-people form ``[T, P, J, 3]``, each frame's people in file order, with ``person_id``
  from the entries' ``person_id`` field where it is ≥ 0 (OpenPose writes ``[-1]`` without
  tracking); a camera with at most one person per frame is read in the single-person form. Nobody
  is chosen here.
- Refused, naming the file: a frame with more than 32 people (``MAX_PEOPLE``), people whose arrays
  of one kind have different lengths, arrays whose length does not fit the layout, a value that is
  not a JSON number (``"12.5"``, ``null``, ``true``), a ``person_id`` given to two people of one frame.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError
from mvbench.interop.people import PeopleStats, check_people_count, slot_people
from mvbench.keypoints import KeypointSet, stack_people
from mvbench.layouts import OPENPOSE_PARTS, Layout, get_layout

PART_SIZES = {"face": 70, "hand_left": 21, "hand_right": 21}
_LAST_INT = re.compile(r"(\d+)(?!.*\d)")


def frame_number(path: str | Path) -> int:
    """The last integer in the file's name (without the extension)."""
    stem = Path(path).name
    stem = stem[: -len(".json")] if stem.lower().endswith(".json") else stem
    m = _LAST_INT.search(stem)
    if m is None:
        raise InputError(path, "no frame number in the file name (expected e.g. cam01.0012.json)")
    return int(m.group(1))


def part_sizes(layout: Layout) -> dict[str, int]:
    """Keypoints per OpenPose array for ``layout`` (the pose array takes what the others leave)."""
    sizes = {p: PART_SIZES.get(p, 0) for p in layout.openpose_parts}
    if "pose" in sizes:
        sizes["pose"] = len(layout) - sum(v for k, v in sizes.items() if k != "pose")
    if sum(sizes.values()) != len(layout) or min(sizes.values()) <= 0:
        raise InputError(
            layout.path or None,
            f"layout {layout.name}: openpose_parts {list(layout.openpose_parts)} "
            f"cannot make {len(layout)} keypoints",
        )
    return sizes


def _numbers(values, key: str, path) -> np.ndarray:
    """A JSON array of numbers as float64; :class:`InputError` naming the file, the key and the first
    value that is not a number (a string such as ``"12.5"``, ``null``, ``true``, a nested list)."""
    if isinstance(values, (list, tuple)) and all(type(v) is float or type(v) is int for v in values):
        return np.asarray(values, dtype=np.float64)  # JSON numbers only (bool is not one: true is no x)
    arr = np.asarray(values if isinstance(values, (list, tuple)) else [values], dtype=object).reshape(-1)
    kinds = np.array([type(v) in (int, float) for v in arr], dtype=bool)
    if not kinds.all() or (isinstance(values, (list, tuple)) and len(arr) != len(values)):
        i = int(np.argmax(~kinds)) if not kinds.all() else 0
        bad = arr[i] if not kinds.all() else values
        raise InputError(
            path,
            f"'{key}' holds {json.dumps(bad)} at position {i}: every value must be a number "
            f"(x, y, confidence)",
        )
    return arr.astype(np.float64)


def _person_array(person: dict, sizes: dict[str, int], path) -> np.ndarray | None:
    """``[J, 3]`` of one person entry, or None when it holds nothing."""
    if "keypoints" in person and "pose_keypoints_2d" not in person:  # mmpose / rtmlib style
        kxy = person["keypoints"]
        flat_xy = (
            [v for pt in kxy for v in (pt if isinstance(pt, (list, tuple)) else [pt])]
            if isinstance(kxy, (list, tuple))
            else kxy
        )
        xy = _numbers(flat_xy, "keypoints", path).reshape(-1, 2)
        sc = _numbers(person.get("keypoint_scores", [1.0] * len(xy)), "keypoint_scores", path).reshape(-1)
        arr = np.column_stack([xy, sc]) if len(sc) == len(xy) else None
        if arr is None or len(arr) != sum(sizes.values()):
            raise InputError(
                path, f"person has {len(xy)} keypoints / {len(sc)} scores, layout needs {sum(sizes.values())}"
            )
        return arr
    blocks, any_data = [], False
    for part, n in sizes.items():
        flat = person.get(OPENPOSE_PARTS[part]) or []
        if not isinstance(flat, (list, tuple)):
            raise InputError(path, f"'{OPENPOSE_PARTS[part]}' is {json.dumps(flat)}, not a list of numbers")
        if len(flat) == 0:
            blocks.append(np.zeros((n, 3)))
            continue
        if len(flat) != 3 * n:
            raise InputError(
                path,
                f"'{OPENPOSE_PARTS[part]}' has {len(flat)} values, the layout needs "
                f"{3 * n} ({n} keypoints × x, y, c): wrong --layout?",
            )
        blocks.append(_numbers(flat, OPENPOSE_PARTS[part], path).reshape(n, 3))
        any_data = True
    return np.concatenate(blocks) if any_data else None


def _person_id(person: dict) -> int:
    """The entry's ``person_id`` (OpenPose writes ``[-1]``, trackers ``[3]`` or ``3``); −1 when it
    gives none or not one whole number."""
    pid = person.get("person_id", -1)
    if isinstance(pid, (list, tuple)) and len(pid) == 1:
        pid = pid[0]
    if isinstance(pid, bool) or not isinstance(pid, (int, float)) or pid != pid or int(pid) != pid:
        return -1
    return max(int(pid), -1)


def _check_same_lengths(entries: list[dict], keys: list[str], path) -> None:
    """People of one frame file must hold arrays of one length per kind (an empty one is a part the
    person lacks): two lengths mean two layouts in one file."""
    for key in keys:
        arrays = (p.get(key) for p in entries)
        lengths = sorted({len(v) for v in arrays if isinstance(v, (list, tuple)) and len(v)})
        if len(lengths) > 1:
            both = " and ".join(map(str, lengths))
            raise InputError(
                path,
                f"people have '{key}' arrays of different lengths ({both} values): "
                f"one keypoint layout per file",
            )


def read_people(
    path: str | Path,
    layout: str | Layout,
) -> tuple[Float[np.ndarray, "people joints 3"], Int[np.ndarray, " people"]]:
    """All people of one frame file, in file order: ``[P, J, 3]`` (raw values, before the
    missing-value rule) and their ``person_id`` ``[P]`` (−1 = none). Entries that hold nothing
    (``{}``, empty arrays) are left out.

    Raises:
        InputError: unreadable JSON, no ``people`` list, arrays of the wrong length, or people whose
            arrays differ in length.
    """
    lay = get_layout(layout)
    sizes = part_sizes(lay)
    try:
        with open(path, "rb") as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"unreadable JSON ({exc})") from None
    people = doc.get("people") if isinstance(doc, dict) else None
    if not isinstance(people, list):
        raise InputError(path, "no 'people' list (not an OpenPose JSON file)")
    entries = [p for p in people if isinstance(p, dict) and p]
    keys = [OPENPOSE_PARTS[part] for part in sizes] + ["keypoints", "keypoint_scores"]
    _check_same_lengths(entries, keys, path)
    arrs, ids = [], []
    for person in entries:
        arr = _person_array(person, sizes, path)
        if arr is not None:
            arrs.append(arr)
            ids.append(_person_id(person))
    return (np.stack(arrs) if arrs else np.zeros((0, len(lay), 3))), np.array(ids, dtype=np.int64)


def clean(raw: Float[np.ndarray, "*batch joints 3"]) -> tuple[Float[np.ndarray, "*batch joints 3"], int]:
    """Apply the missing-value rule to ``[..., J, 3]``: confidence ≤ 0 → NaN xy, confidence 0;
    confidence > 1 → 1 (returns the count clipped)."""
    out = np.array(raw, dtype=np.float64)
    conf = out[..., 2]
    missing = ~(conf > 0) | ~np.isfinite(out[..., :2]).all(-1)
    out[missing, :2] = np.nan
    clipped = int((conf > 1).sum())
    out[..., 2] = np.where(missing, 0.0, np.minimum(conf, 1.0))
    return out, clipped


def read_openpose_folder(folder: str | Path, layout: str | Layout) -> tuple[KeypointSet, PeopleStats]:
    """One camera's folder of per-frame JSON files → a :class:`KeypointSet` holding every person
    (the several-people form where a frame holds two or more) and what was met.

    Raises:
        InputError: no JSON file, two files with the same frame number, or a bad file (named).
    """
    folder = Path(folder)
    lay = get_layout(layout)
    files = [p for p in folder.iterdir() if p.suffix.lower() == ".json"] if folder.is_dir() else []
    if not files:
        raise InputError(folder, "no .json files (expected one OpenPose JSON per frame)")
    numbers = np.array([frame_number(p) for p in files], dtype=np.int64)
    order = np.argsort(numbers, kind="stable")
    numbers = numbers[order]
    dup = np.flatnonzero(np.diff(numbers) == 0)
    if dup.size:
        a, b = files[order[dup[0]]], files[order[dup[0] + 1]]
        raise InputError(folder, f"{a.name} and {b.name} both have frame number {numbers[dup[0]]}")
    clipped_total, frames, frame_ids = 0, [], []
    for t, k in enumerate(order):
        raw, ids = read_people(files[k], lay)
        people, clipped = clean(raw)
        clipped_total += clipped
        keep = (people[..., 2] > 0).any(-1)  # people with no keypoint at all are nothing
        check_people_count(int(keep.sum()), files[k], int(numbers[t]))
        frames.append(people[keep])
        frame_ids.append(ids[keep])
    padded = stack_people(frames, len(lay))
    person_id = np.full(padded.shape[:2], -1, dtype=np.int64)
    for t, ids in enumerate(frame_ids):
        person_id[t, : len(ids)] = ids
    kp, stats = slot_people(padded, person_id, numbers, lay.name, lambda t: files[order[t]])
    stats.clipped_confidences = clipped_total
    return kp, stats
