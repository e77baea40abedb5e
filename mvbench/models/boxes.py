"""Person boxes for top-down models (``--boxes``): every person a source gives gets its own crop.

| ``--boxes``          | boxes from                                                    | people per frame |
| -------------------- | ------------------------------------------------------------- | ---------------- |
| ``keypoints:SOURCE`` (or bare ``SOURCE``) | the extent of that source's keypoints with confidence ≥ 0.3, grown by ``margin`` (10 %) of its size on every side (keypoints sit inside the body outline) | as the file: one, or one per person slot of a several-people file |
| ``FILE.csv``         | rows ``recording,camera,frame,x0,y0,x1,y1[,score]`` (``recording`` = ``subject/session/recording``); every row a person, best ``score`` first | one where no frame of the file has two rows, else several |
| ``FILE.onnx``        | a YOLO-style person detector (:mod:`mvbench.models.detector`): every person kept by NMS, best first (at most 32) | several |
| ``triangulated:SOURCE`` | the subject's 3D reference ``<recording>/triangulated/<SOURCE>.npz`` projected into the camera through the session's calibration (full lens model); the extent of the joints that land inside the image in front of the camera, grown as keypoint boxes; NaN with fewer than 2 such joints; a frame between the reference's frames takes the nearest one within ``max_gap`` (5) frames, else NaN | one (the subject) |

No person is chosen here: with several boxes per frame every box becomes a person slot and
``mvbench predict`` writes the several-people keypoint form (``docs/predict.md``); which person is
the infant is decided later, against the subject's 3D reference. A frame without a box (fewer than
2 confident keypoints, no CSV row, no detection, no reference nearby) gets a NaN box; the model's
keypoints there are NaN with confidence 0.

A box source gives ``for_camera(recording, camera) -> fn(frame_index [T], images [T,H,W,3] | None)``
returning ``[T, 4]`` or ``[T, 5]`` (one person; the 5th column a score) or ``[T, P, 4|5]`` (several;
NaN rows where a frame has fewer), and ``fingerprint(recording, camera=None)``: a digest of the
content the boxes come from (:func:`mvbench._digest.file_digest` of the files, the CSV's rows),
never of paths or modification times.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float

from mvbench import _digest
from mvbench._digest import file_digest
from mvbench.errors import InputError
from mvbench.validation._keypoints import MAX_PEOPLE

if TYPE_CHECKING:
    from mvbench.cohort import Recording
    from mvbench.models.detector import DetectorBoxes
    from mvbench.models.device import Device

CONF_MIN = 0.3

#: ``fn(frame_index [T], images [T, H, W, 3] | None) -> boxes [T, 4|5] or [T, P, 4|5]`` (module docstring).
BoxFn = Callable[..., Float[np.ndarray, "frames ..."]]


def keypoint_extent(
    keypoints: Float[np.ndarray, "*lead joints 3"], margin: float = 0.1, conf_min: float = CONF_MIN
) -> Float[np.ndarray, "*lead 4"]:
    """``keypoints [..., J, 3]`` → ``[..., 4]`` boxes: extent of confident keypoints, grown by ``margin``.

    Rows with fewer than 2 keypoints of confidence ≥ ``conf_min`` give NaN.
    """
    k = np.asarray(keypoints, dtype=np.float64)
    ok = (k[..., 2] >= conf_min) & np.isfinite(k[..., :2]).all(axis=-1)
    x = np.where(ok, k[..., 0], np.nan)
    y = np.where(ok, k[..., 1], np.nan)
    enough = ok.sum(axis=-1) >= 2
    with warnings.catch_warnings():  # all-NaN rows: handled below
        warnings.simplefilter("ignore", RuntimeWarning)
        box = np.stack([np.nanmin(x, -1), np.nanmin(y, -1), np.nanmax(x, -1), np.nanmax(y, -1)], axis=-1)
    grow = margin * np.maximum(box[..., 2:] - box[..., :2], 1.0)
    box = np.concatenate([box[..., :2] - grow, box[..., 2:] + grow], axis=-1)
    box[~enough] = np.nan
    return box


class KeypointBoxes:
    """Boxes from the cohort's keypoint files of ``source`` (one per person slot)."""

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

    def fingerprint(self, recording: Recording, camera: str | None = None) -> str:
        d = recording.path / "keypoints" / self.source
        files = [d / f"{camera}.npz"] if camera else (sorted(d.glob("*.npz")) if d.is_dir() else [])
        return _fingerprint(f"{self.name}:{self.margin}", *(f"{p.name}={file_digest(p)}" for p in files))


class CsvBoxes:
    """Boxes from a CSV file (module table); read once.

    Raises:
        InputError: a missing or unreadable file, missing columns, no rows, a cell that is not a
            number (naming its line and column), frame numbers that are not whole frames (times in
            seconds are refused, not rounded), boxes that are not finite with x1 > x0 and y1 > y0,
            or a frame with more than 32 boxes.
    """

    NEED = ("recording", "camera", "frame", "x0", "y0", "x1", "y1")

    def __init__(self, path: str | Path) -> None:
        import pandas as pd

        self.path = Path(path)
        self.name = str(self.path)
        if self.path.is_dir():
            raise InputError(self.path, "is a folder, not a boxes CSV file")
        try:
            df = pd.read_csv(self.path, dtype={"recording": str, "camera": str})
        except FileNotFoundError:
            raise InputError(self.path, "boxes file not found") from None
        except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
            raise InputError(self.path, f"unreadable boxes CSV ({type(exc).__name__}: {exc})") from None
        need = list(self.NEED)
        missing = [c for c in need if c not in df.columns]
        if missing:
            raise InputError(
                self.path, f"boxes CSV lacks column(s) {', '.join(missing)} (need {', '.join(need)}[, score])"
            )
        if not len(df):
            raise InputError(
                self.path, f"boxes CSV has a header but no rows (one row per person box: {', '.join(need)})"
            )
        self._has_score = "score" in df
        cols = ["x0", "y0", "x1", "y1"] + (["score"] if self._has_score else [])
        for col in ["frame", *cols]:
            df[col] = self._numbers(df[col], col)
        for col in ("recording", "camera"):
            empty = df[col].isna().to_numpy()
            if empty.any():
                raise InputError(self.path, f"line {int(np.argmax(empty)) + 2}: empty {col}")
        frame = df["frame"].to_numpy(np.float64)
        whole = np.isfinite(frame) & (frame == np.round(frame)) & (frame >= 0)
        if not whole.all():
            row = int(np.argmax(~whole))
            raise InputError(
                self.path,
                f"line {row + 2}: frame {frame[row]:g} is not a frame number (whole, ≥ 0, "
                f"counted from 0 in the video); times in seconds are not frame numbers: "
                f"multiply by the frame rate",
            )
        xy = df[["x0", "y0", "x1", "y1"]].to_numpy(np.float64)
        bad = ~np.isfinite(xy).all(1) | (xy[:, 2] <= xy[:, 0]) | (xy[:, 3] <= xy[:, 1])
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(
                self.path,
                f"line {row + 2}: box {xy[row].tolist()}: boxes must be finite with x1 > x0 and y1 > y0",
            )
        # best score first within a frame (a stable sort keeps the file's order otherwise)
        df = df.assign(_row=np.arange(len(df)), _score=df["score"] if self._has_score else 0.0)
        df = df.sort_values(
            ["recording", "camera", "frame", "_score", "_row"],
            ascending=[True, True, True, False, True],
            kind="stable",
        )
        slot = df.groupby(["recording", "camera", "frame"], sort=False).cumcount().to_numpy()
        if len(df) and slot.max() >= MAX_PEOPLE:
            bad = df.iloc[int(np.argmax(slot >= MAX_PEOPLE))]
            raise InputError(
                self.path,
                f"{bad['recording']} {bad['camera']} frame {int(bad['frame'])} has more than "
                f"{MAX_PEOPLE} boxes: filter the detections (score, size) first",
            )
        self.multi = bool(len(df) and slot.max() > 0)
        self._by: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        values, slot_all = df[cols].to_numpy(np.float64), slot
        for (rec, cam), idx in df.groupby(["recording", "camera"], sort=False).indices.items():
            frames, first = np.unique(df["frame"].to_numpy(np.int64)[idx], return_inverse=True)
            box = np.full((len(frames), int(slot_all[idx].max()) + 1, len(cols)), np.nan)
            box[first, slot_all[idx]] = values[idx]
            self._by[(str(rec), str(cam))] = (frames, box if self.multi else box[:, 0])

    def _numbers(self, column, name: str):
        """``column`` as floats; :class:`InputError` naming the first line whose cell is not a number."""
        import pandas as pd

        num = pd.to_numeric(column, errors="coerce")
        bad = num.isna().to_numpy()  # an empty cell or text
        if bad.any():
            row = int(np.argmax(bad))
            cell = column.iloc[row]
            what = "is empty" if pd.isna(cell) else f"= {cell!r} is not a number"
            raise InputError(self.path, f"line {row + 2}: {name} {what}")
        return num.astype(np.float64)

    def check_cohort(self, pairs: list[tuple[Recording, str]]) -> list[str]:
        """Hold the file against the ``(recording, camera)`` pairs that will be run: rows naming a
        recording or camera that is not among them are an error when no row matches any (a wrong
        id form: ``recording`` is ``subject/session/recording``), else a warning naming them; pairs
        without a row get a warning naming them (their frames get no box, so no keypoints).

        Returns:
            the warnings.

        Raises:
            InputError: no row of the file names one of ``pairs``.
        """
        wanted = {(rec.id, cam) for rec, cam in pairs}
        have = set(self._by)
        stray = sorted(have - wanted)
        if wanted and not (have & wanted):
            sample = ", ".join(f"{r} {c}" for r, c in stray[:3])
            ids = ", ".join(f"{r} {c}" for r, c in sorted(wanted)[:3])
            raise InputError(
                self.path,
                f"no row names a recording and camera of the cohort (the file has {sample}"
                f"{', …' if len(stray) > 3 else ''}; the cohort has {ids}"
                f"{', …' if len(wanted) > 3 else ''}: recording is subject/session/recording, "
                f"camera a name of session.toml)",
            )
        out = []
        if stray:
            out.append(
                f"{self.path}: {len(stray)} recording/camera name(s) match nothing in the cohort, their rows are "
                f"not used: {', '.join(f'{r} {c}' for r, c in stray[:5])}{', …' if len(stray) > 5 else ''}"
            )
        without = sorted(wanted - have)
        if without:
            out.append(
                f"{self.path}: no box for {len(without)} of {len(wanted)} camera(s) with video, which get no "
                f"keypoints: {', '.join(f'{r} {c}' for r, c in without[:5])}{', …' if len(without) > 5 else ''}"
            )
        return out

    def _camera(self, recording: Recording, camera: str) -> tuple[np.ndarray, np.ndarray]:
        width = 5 if self._has_score else 4
        empty = np.zeros((0, 1, width) if self.multi else (0, width))
        return self._by.get((recording.id, camera), (np.zeros(0, np.int64), empty))

    def for_camera(self, recording: Recording, camera: str) -> BoxFn:
        frames, box = self._camera(recording, camera)
        return lambda f, images=None: _lookup(frames, box, f)

    def fingerprint(self, recording: Recording, camera: str | None = None) -> str:
        cams = [camera] if camera else recording.session.cameras
        parts = []
        for cam in cams:
            frames, box = self._camera(recording, cam)
            parts.append(f"{cam}={_digest.key(frames, box, algorithm='sha1')}:{box.shape}")
        return _fingerprint(f"csv:multi={self.multi}", *parts)


class TriangulatedBoxes:
    """Boxes from the subject's 3D reference reprojected into each camera (module table).

    Args:
        source: the reference's name (``<recording>/triangulated/<source>.npz``).
        margin: growth on every side, as :func:`keypoint_extent`.
        max_gap: frames from the nearest reference frame still given its box.
    """

    def __init__(self, source: str, margin: float = 0.1, max_gap: int = 5) -> None:
        self.source, self.margin, self.max_gap = source, margin, int(max_gap)
        self.name = f"triangulated:{source}"

    def path(self, recording: Recording) -> Path:
        return recording.path / "triangulated" / f"{self.source}.npz"

    def for_camera(self, recording: Recording, camera: str) -> BoxFn:
        from mvbench.triangulation import read_triangulation

        path = self.path(recording)
        if not path.exists():
            raise InputError(
                path,
                f"no triangulated {self.source} reference for the person boxes "
                f"(mvbench triangulate {recording.path} --source {self.source})",
            )
        tri, meta = read_triangulation(path)
        box = reprojected_boxes(tri.points, recording.session.rig()[camera], self.margin)
        have = np.asarray(meta["frame_index"], dtype=np.int64)
        return lambda frames, images=None: _nearest(have, box, frames, self.max_gap)

    def fingerprint(self, recording: Recording, camera: str | None = None) -> str:
        return _fingerprint(
            f"{self.name}:{self.margin}:{self.max_gap}",
            file_digest(self.path(recording)),
            file_digest(recording.session.calibration_path),
            camera or "",
        )


def reprojected_boxes(
    points_world: Float[np.ndarray, "frames joints 3"],
    camera,
    margin: float = 0.1,
) -> Float[np.ndarray, "frames 4"]:
    """``[T, J, 3]`` world mm → ``[T, 4]`` boxes in ``camera`` (a :class:`mvbench.Camera`): the
    extent of the joints projected inside the image and in front of the camera, grown by ``margin``.

    Joints that are NaN, behind the camera or outside the image drop out; a joint whose pinhole
    projection lies more than an image size beyond the border drops out too (far outside the field
    of view the lens polynomial can fold a point back into the picture). Fewer than 2 joints: NaN.
    """
    pts = np.asarray(points_world, dtype=np.float64)
    uv = camera.project(pts)
    cam = camera.world_to_camera(pts)
    W, H = camera.size
    with np.errstate(divide="ignore", invalid="ignore"):
        ideal = np.einsum("ij,...j->...i", camera.K, cam)
        ideal = ideal[..., :2] / ideal[..., 2:]
    inside = (
        np.isfinite(uv).all(-1)
        & (cam[..., 2] > 0)
        & (uv[..., 0] >= -0.5)
        & (uv[..., 0] <= W - 0.5)
        & (uv[..., 1] >= -0.5)
        & (uv[..., 1] <= H - 0.5)
        & (np.abs(ideal[..., 0] - W / 2) <= 1.5 * W)
        & (np.abs(ideal[..., 1] - H / 2) <= 1.5 * H)
    )
    kp = np.concatenate(
        [np.where(inside[..., None], uv, np.nan), inside[..., None].astype(np.float64)], axis=-1
    )
    return keypoint_extent(kp, margin, conf_min=0.5)


def _fingerprint(*parts: str) -> str:
    # SHA-1: a box source's fingerprint is kept in the prediction files (mvbench.models.predict)
    return _digest.key("|".join(parts), algorithm="sha1")


def _lookup(have: np.ndarray, box: np.ndarray, frames) -> np.ndarray:
    """Rows of ``box [F, ...]`` for ``frames`` (``have [F]`` sorted); NaN where a frame has none."""
    frames = np.asarray(frames, dtype=np.int64)
    out = np.full((len(frames),) + box.shape[1:], np.nan)
    if len(have):
        i = np.clip(np.searchsorted(have, frames), 0, len(have) - 1)
        hit = have[i] == frames
        out[hit] = box[i[hit]]
    return out


def _nearest(have: np.ndarray, box: np.ndarray, frames, max_gap: int) -> np.ndarray:
    """Rows of ``box`` at the nearest frame of ``have`` (sorted; ties to the earlier) within ``max_gap``."""
    frames = np.asarray(frames, dtype=np.int64)
    out = np.full((len(frames),) + box.shape[1:], np.nan)
    if not len(have):
        return out
    right = np.clip(np.searchsorted(have, frames), 0, len(have) - 1)
    left = np.clip(right - 1, 0, len(have) - 1)
    pick = np.where(np.abs(have[left] - frames) <= np.abs(have[right] - frames), left, right)
    near = np.abs(have[pick] - frames) <= max_gap
    out[near] = box[pick[near]]
    return out


def resolve_boxes(
    spec: str, device: Device | None = None
) -> KeypointBoxes | CsvBoxes | DetectorBoxes | TriangulatedBoxes:
    """``keypoints:SOURCE`` | ``SOURCE`` | ``triangulated:SOURCE`` | ``FILE.csv`` | ``FILE.onnx`` → a box source
    (a detector on ``device``, :mod:`mvbench.models.device`; None: CUDA when present, else CPU).

    Raises:
        InputError: a CSV or ONNX file that is missing or unreadable.
    """
    if spec.startswith("keypoints:"):
        return KeypointBoxes(spec.split(":", 1)[1])
    if spec.startswith("triangulated:"):
        return TriangulatedBoxes(spec.split(":", 1)[1])
    low = spec.lower()
    if low.endswith(".csv"):
        return CsvBoxes(spec)
    if low.endswith(".onnx"):
        from mvbench.models.detector import DetectorBoxes
        from mvbench.models.device import provider_for

        provider, index = provider_for(device, "auto")
        return DetectorBoxes(spec, provider=provider, device_index=index)
    if not spec:
        raise InputError(None, "empty --boxes (keypoints:SOURCE, triangulated:SOURCE, FILE.csv or FILE.onnx)")
    return KeypointBoxes(spec)


def absolute_boxes(spec: str) -> str:
    """``spec`` with a ``FILE.csv`` / ``FILE.onnx`` made absolute (cohort sources unchanged)."""
    if spec.lower().endswith((".csv", ".onnx")) and not spec.startswith(("keypoints:", "triangulated:")):
        return str(Path(spec).expanduser().absolute())
    return spec
