"""Run a top-down 2D model over a cohort's videos into a keypoint source (``mvbench predict``).

For every recording and camera with ``videos/<camera>.mp4`` it writes
``keypoints/<out_source>/<camera>.npz`` (DESIGN §4, with ``bbox`` = the person box used and
``model`` = the spec that made it). Resumable per file: a file already written by the same spec
and frame choice is kept; one from another spec is an error unless ``force``. Files are written
atomically, so an interrupted run leaves only whole files.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from mvbench import _atomic
from mvbench.cohort import load_cohort
from mvbench.errors import InputError
from mvbench.keypoints import validate

if TYPE_CHECKING:
    from mvbench.cohort import Cohort, Recording
    from mvbench.models.topdown import TopDownModel


@dataclasses.dataclass
class PredictSummary:
    written: list[Path] = dataclasses.field(default_factory=list)
    kept: list[Path] = dataclasses.field(default_factory=list)
    no_video: list[str] = dataclasses.field(default_factory=list)
    frames: int = 0


def frame_count(video: str | Path) -> int:
    """Frames the container declares (0 when it does not say)."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        return max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0) if cap.isOpened() else 0
    finally:
        cap.release()


def _stamp(spec: str, frames: str, stride: int) -> str:
    return f"{spec} | frames={frames}" + (f" stride={stride}" if frames == "sampled" else "")


def _existing_stamp(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["model"]) if "model" in z.files else ""
    except Exception:  # noqa: BLE001 - an unreadable old file is simply redone
        return None


def jobs(cohort: Cohort) -> list[tuple[Recording, str]]:
    """``(recording, camera)`` pairs of the cohort, in study order."""
    return [(rec, cam) for rec in cohort.recordings for cam in rec.session.cameras]


def predict_cohort(cohort_path: str | Path, model: TopDownModel, out_source: str, *, frames: str = "sampled", stride: int = 10,
                   force: bool = False, on_start: Callable[[int], None] | None = None,
                   on_frames: Callable[[int], None] | None = None,
                   on_file: Callable[[str], None] | None = None) -> PredictSummary:
    """Run ``model`` (a :class:`~mvbench.models.topdown.TopDownModel`, boxes attached) over a cohort.

    Args:
        frames: ``sampled`` (frame_index % stride == 0, what ``mvbench evaluate`` scores) or ``all``.
        on_start: called with the total number of frames to run (for a progress bar).
        on_frames: called with the number of frames after each batch; on_file with each camera done.

    Raises:
        InputError: an unreadable video, a model whose outputs don't match its layout, an output
            file made by another spec (without ``force``), missing person boxes.
    """
    if frames not in ("sampled", "all"):
        raise InputError(None, f"--frames must be sampled or all, got {frames!r}")
    if not out_source or "/" in out_source or out_source.startswith("."):
        raise InputError(None, f"--out-source must be a plain folder name, got {out_source!r}")
    cohort = load_cohort(cohort_path)  # registers COHORT/layouts/, which the model's layout may be
    model.n_joints  # noqa: B018 - an unknown layout fails here, before any work
    stamp = _stamp(model.spec, frames, stride)
    summary = PredictSummary()
    todo = []
    for rec, cam in jobs(cohort):
        video, out = rec.video_path(cam), rec.keypoint_path(out_source, cam)
        if not video.exists():
            summary.no_video.append(f"{rec.id}/{cam}")
            continue
        if out.exists() and not force:
            old = _existing_stamp(out)
            if old == stamp:
                summary.kept.append(out)
                continue
            if old is not None:
                raise InputError(out, f"exists, written by {old or 'another tool'!r}, not {stamp!r} "
                                      f"(use --force or another --out-source)")
        todo.append((rec, cam, video, out, frame_count(video)))
    if on_start is not None:
        on_start(sum(n if frames == "all" else -(-n // stride) for *_, n in todo))
    for rec, cam, video, out, n in todo:
        # a container that does not declare its length is read to its end
        wanted = None if frames == "all" else np.arange(0, n if n > 0 else 10**7, stride)
        kp = model.run_video(video, model.boxes.for_camera(rec, cam), wanted, on_batch=on_frames)
        if kp is None:
            raise InputError(video, "no frame could be decoded (empty or unreadable video)")
        validate(kp, out)
        _atomic.save_npz(out, keypoints=kp.keypoints.astype(np.float32), frame_index=kp.frame_index,
                         layout=np.array(kp.layout), bbox=kp.bbox.astype(np.float32), model=np.array(stamp))
        summary.written.append(out)
        summary.frames += len(kp)
        if on_file is not None:
            on_file(f"{rec.id}/{cam}")
    return summary
