"""Person boxes for top-down models (``--boxes``): one subject per recording.

| ``--boxes``          | boxes from                                                                  |
| -------------------- | --------------------------------------------------------------------------- |
| ``keypoints:SOURCE`` (or bare ``SOURCE``) | the extent of that source's keypoints with confidence ≥ 0.3, grown by ``margin`` (10 %) of its size on every side (keypoints sit inside the body outline) |
| ``FILE.csv``         | rows ``recording,camera,frame,x0,y0,x1,y1[,score]`` (``recording`` = ``subject/session/recording``) |
| ``FILE.onnx``        | a YOLO-style person detector (:mod:`mvbench.models.detector`)               |

One subject per recording: where a frame has several candidate boxes (CSV rows, detections after
NMS) the one with the highest score is used, ties going to the larger box. A frame without a box
(fewer than 2 confident keypoints, no CSV row, no detection) gets a NaN box; the model's keypoints
there are NaN with confidence 0.

A box source gives ``for_camera(recording, camera) -> fn(frame_index [T], images [T,H,W,3] | None) -> [T, 4]``
(or ``[T, 5]`` with the detector's score last: a detector and a CSV with ``score`` give it).
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float

from mvbench.errors import InputError

if TYPE_CHECKING:
    from mvbench.cohort import Recording
    from mvbench.models.detector import DetectorBoxes

CONF_MIN = 0.3

#: ``fn(frame_index [T], images [T, H, W, 3] | None) -> boxes [T, 4] or [T, 5]`` (module docstring).
BoxFn = Callable[..., Float[np.ndarray, "frames box"]]


def keypoint_extent(keypoints: Float[np.ndarray, "frames joints 3"], margin: float = 0.1,
                    conf_min: float = CONF_MIN) -> Float[np.ndarray, "frames 4"]:
    """``keypoints [T, J, 3]`` → ``[T, 4]`` boxes: extent of confident keypoints, grown by ``margin``.

    Frames with fewer than 2 keypoints of confidence ≥ ``conf_min`` give NaN.
    """
    k = np.asarray(keypoints, dtype=np.float64)
    ok = (k[..., 2] >= conf_min) & np.isfinite(k[..., :2]).all(axis=-1)
    x = np.where(ok, k[..., 0], np.nan)
    y = np.where(ok, k[..., 1], np.nan)
    enough = ok.sum(axis=1) >= 2
    with warnings.catch_warnings():  # all-NaN frames: handled below
        warnings.simplefilter("ignore", RuntimeWarning)
        box = np.stack([np.nanmin(x, 1), np.nanmin(y, 1), np.nanmax(x, 1), np.nanmax(y, 1)], axis=-1)
    grow = margin * np.maximum(box[:, 2:] - box[:, :2], 1.0)
    box = np.concatenate([box[:, :2] - grow, box[:, 2:] + grow], axis=-1)
    box[~enough] = np.nan
    return box


class KeypointBoxes:
    """Boxes from the cohort's keypoint files of ``source``."""

    def __init__(self, source: str, margin: float = 0.1):
        self.source, self.margin = source, margin
        self.name = f"keypoints:{source}"

    def for_camera(self, recording: Recording, camera: str) -> BoxFn:
        path = recording.keypoint_path(self.source, camera)
        if not path.exists():
            raise InputError(path, f"no {self.source} keypoints for the person boxes of camera {camera}")
        kp = recording.load(self.source, camera)
        box = keypoint_extent(kp.keypoints, self.margin)
        return lambda frames, images=None: _lookup(kp.frame_index, box, frames)

    def fingerprint(self, recording: Recording) -> str:
        d = recording.path / "keypoints" / self.source
        h = hashlib.sha1(f"{self.name}:{self.margin}".encode())
        for p in sorted(d.glob("*.npz")) if d.is_dir() else []:
            st = p.stat()
            h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
        return h.hexdigest()


class CsvBoxes:
    """Boxes from a CSV file (module table); read once."""

    def __init__(self, path: str | Path) -> None:
        import pandas as pd

        self.path = Path(path)
        self.name = str(self.path)
        try:
            df = pd.read_csv(self.path)
        except FileNotFoundError:
            raise InputError(self.path, "boxes file not found") from None
        except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
            raise InputError(self.path, f"unreadable boxes CSV ({type(exc).__name__}: {exc})") from None
        need = ["recording", "camera", "frame", "x0", "y0", "x1", "y1"]
        missing = [c for c in need if c not in df.columns]
        if missing:
            raise InputError(self.path, f"boxes CSV lacks column(s) {', '.join(missing)} (need {', '.join(need)}[, score])")
        xy = df[["x0", "y0", "x1", "y1"]].to_numpy(np.float64)
        if not np.isfinite(xy).all() or np.any(xy[:, 2] <= xy[:, 0]) or np.any(xy[:, 3] <= xy[:, 1]):
            raise InputError(self.path, "boxes must be finite with x1 > x0 and y1 > y0")
        self._has_score = "score" in df
        df = df.assign(_score=df["score"] if "score" in df else 0.0,
                       _area=(xy[:, 2] - xy[:, 0]) * (xy[:, 3] - xy[:, 1]))
        # one subject: the highest score per frame, then the largest box
        df = df.sort_values(["_score", "_area"], ascending=False).drop_duplicates(["recording", "camera", "frame"])
        cols = ["x0", "y0", "x1", "y1"] + (["score"] if "score" in df else [])
        self._by = {key: (g["frame"].to_numpy(np.int64), g[cols].to_numpy(np.float64))
                    for key, g in df.groupby(["recording", "camera"])}

    def for_camera(self, recording: Recording, camera: str) -> BoxFn:
        width = 5 if self._has_score else 4
        frames, box = self._by.get((recording.id, camera), (np.zeros(0, np.int64), np.zeros((0, width))))
        order = np.argsort(frames)
        return lambda f, images=None: _lookup(frames[order], box[order], f)

    def fingerprint(self, recording: Recording) -> str:
        st = self.path.stat()
        return f"{self.path}:{st.st_size}:{st.st_mtime_ns}"


def _lookup(have: np.ndarray, box: np.ndarray, frames) -> np.ndarray:
    """Rows of ``box`` for ``frames`` (``have`` sorted); NaN where a frame has none."""
    frames = np.asarray(frames, dtype=np.int64)
    out = np.full((len(frames), box.shape[1]), np.nan)
    if len(have):
        i = np.clip(np.searchsorted(have, frames), 0, len(have) - 1)
        hit = have[i] == frames
        out[hit] = box[i[hit]]
    return out


def resolve_boxes(spec: str) -> KeypointBoxes | CsvBoxes | DetectorBoxes:
    """``keypoints:SOURCE`` | ``SOURCE`` | ``FILE.csv`` | ``FILE.onnx`` → a box source.

    Raises:
        InputError: a CSV or ONNX file that is missing or unreadable.
    """
    if spec.startswith("keypoints:"):
        return KeypointBoxes(spec.split(":", 1)[1])
    low = spec.lower()
    if low.endswith(".csv"):
        return CsvBoxes(spec)
    if low.endswith(".onnx"):
        from mvbench.models.detector import DetectorBoxes

        return DetectorBoxes(spec)
    if not spec:
        raise InputError(None, "empty --boxes (keypoints:SOURCE, FILE.csv or FILE.onnx)")
    return KeypointBoxes(spec)
