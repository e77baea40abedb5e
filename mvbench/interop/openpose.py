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
- Several people in a frame: the one closest to the previous frame's choice (mean pixel distance
  over the keypoints both have) is kept; where there is no previous choice or no shared keypoint,
  the one with the highest mean confidence (missing keypoints count 0). Continuity first keeps one
  track through a frame where a second person scores higher; the count of such frames is reported.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
from jaxtyping import Float

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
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
        raise InputError(layout.path or None, f"layout {layout.name}: openpose_parts {list(layout.openpose_parts)} "
                                              f"cannot make {len(layout)} keypoints")
    return sizes


def _person_array(person: dict, sizes: dict[str, int], path) -> np.ndarray | None:
    """``[J, 3]`` of one person entry, or None when it holds nothing."""
    if not isinstance(person, dict) or not person:
        return None
    if "keypoints" in person and "pose_keypoints_2d" not in person:  # mmpose / rtmlib style
        xy = np.asarray(person["keypoints"], dtype=np.float64).reshape(-1, 2)
        sc = np.asarray(person.get("keypoint_scores", np.ones(len(xy))), dtype=np.float64).reshape(-1)
        arr = np.column_stack([xy, sc]) if len(sc) == len(xy) else None
        if arr is None or len(arr) != sum(sizes.values()):
            raise InputError(path, f"person has {len(xy)} keypoints / {len(sc)} scores, layout needs {sum(sizes.values())}")
        return arr
    blocks, any_data = [], False
    for part, n in sizes.items():
        flat = person.get(OPENPOSE_PARTS[part]) or []
        if len(flat) == 0:
            blocks.append(np.zeros((n, 3)))
            continue
        if len(flat) != 3 * n:
            raise InputError(path, f"'{OPENPOSE_PARTS[part]}' has {len(flat)} values, the layout needs "
                                   f"{3 * n} ({n} keypoints × x, y, c): wrong --layout?")
        blocks.append(np.asarray(flat, dtype=np.float64).reshape(n, 3))
        any_data = True
    return np.concatenate(blocks) if any_data else None


def read_people(path: str | Path, layout: str | Layout) -> Float[np.ndarray, "people joints 3"]:
    """All people of one frame file as ``[P, J, 3]`` (raw values, before the missing-value rule).

    Raises:
        InputError: unreadable JSON, no ``people`` list, or arrays of the wrong length.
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
    arrs = [a for a in (_person_array(p, sizes, path) for p in people) if a is not None]
    return np.stack(arrs) if arrs else np.zeros((0, len(lay), 3))


@dataclasses.dataclass
class ReadStats:
    """What :func:`read_openpose_folder` met: frames, empty frames, multi-person frames (and how each
    was decided), confidences clipped to 1."""

    frames: int = 0
    empty_frames: int = 0
    multi_person_frames: int = 0
    by_continuity: int = 0
    by_confidence: int = 0
    clipped_confidences: int = 0

    def summary(self) -> str:
        return (f"{self.frames} frames, {self.empty_frames} with nobody, {self.multi_person_frames} with several "
                f"people ({self.by_continuity} kept by continuity, {self.by_confidence} by mean confidence)"
                + (f", {self.clipped_confidences} confidences > 1 clipped" if self.clipped_confidences else ""))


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


def choose_person(people: Float[np.ndarray, "people joints 3"], previous: Float[np.ndarray, "joints 3"] | None,
                  ) -> tuple[int, str]:
    """Index of the person to keep among ``people`` ``[P, J, 3]`` (already cleaned), and the rule that
    decided (``"continuity"`` or ``"confidence"``); see the module docstring."""
    if previous is not None:
        with np.errstate(invalid="ignore"):
            d = np.linalg.norm(people[..., :2] - previous[None, :, :2], axis=-1)  # [P, J]
            shared = np.isfinite(d)
            mean = np.where(shared.any(-1), np.nansum(d, -1) / np.maximum(shared.sum(-1), 1), np.inf)
        if np.isfinite(mean).any():
            return int(np.argmin(mean)), "continuity"
    return int(np.argmax(people[..., 2].mean(-1))), "confidence"


def read_openpose_folder(folder: str | Path, layout: str | Layout) -> tuple[KeypointSet, ReadStats]:
    """One camera's folder of per-frame JSON files → a :class:`KeypointSet` (and what was met).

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
    stats = ReadStats(frames=len(files))
    out = np.full((len(files), len(lay), 3), np.nan)
    out[..., 2] = 0.0
    previous = None
    for t, k in enumerate(order):
        people, clipped = clean(read_people(files[k], lay))
        stats.clipped_confidences += clipped
        people = people[(people[..., 2] > 0).any(-1)]  # people with no keypoint at all are nothing
        if len(people) == 0:
            stats.empty_frames += 1
            continue
        pick = 0
        if len(people) > 1:
            stats.multi_person_frames += 1
            pick, rule = choose_person(people, previous)
            if rule == "continuity":
                stats.by_continuity += 1
            else:
                stats.by_confidence += 1
        out[t] = people[pick]
        previous = people[pick]
    kp = KeypointSet(out.astype(np.float32), numbers, lay.name)
    return kp, stats
