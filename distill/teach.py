"""The teacher cache from real models (``mvbench distill teach``): pose + depth + normals +
segmentation run on each recording's sampled video frames, written in the schema of
:mod:`distill.teachers.cached` (one ``.npz`` per recording, camera and frame).

Per frame: the person box (``--boxes``) gives the crop (padding 1.25, aspect 0.75, ``crop_hw``);
the pose model's Goliath-308 keypoints are mapped from image px into that crop; the dense maps are
predicted on the same crop and resampled to ``crop_hw``. No instance-segmentation detector runs
here, so the infant ``mask`` is the teacher segmentation's foreground: classes other than 0
(background) and other than ``mask_exclude`` (configuration: class ids differ between Sapiens 1
and 2). ``det_score`` is the boxes' score (a CSV ``score`` column), else 1;
``touches_edge`` is whether the box reaches the frame border; ``depth`` is NaN and ``normals`` 0
off the mask. Frames without a box are skipped (counted). The boxes must give one person per frame
(``keypoints:SOURCE`` of a single-person source, ``triangulated:SOURCE``, a CSV with one row per
frame): the cache labels the subject, and a detector's several boxes do not say which is the infant.

Resumable per camera: each camera folder of the cache keeps a stamp (``.inputs``: a digest of the
four model files' content, the specs, the boxes' content, the crop and the excluded classes); a
label is kept when its camera's stamp matches, and the camera is labelled afresh when the models or
the boxes changed (a folder without a stamp, from an older cache, keeps its labels).

One task per recording and camera (its label files written by the task, atomically), in this
process or on a Dask cluster (:mod:`mvbench.models.cluster`), the models on ``--device``
(:mod:`mvbench.models.device`); the frames are decoded ahead in a thread while the four models run
on the current chunk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from jaxtyping import UInt8

from distill.teachers.base import TeacherLabel
from distill.teachers.cached import label_path, write_label
from mvbench import _digest
from mvbench.cohort import load_cohort
from mvbench.errors import InputError
from mvbench.layouts import convert
from mvbench.models.affine import apply_affine
from mvbench.models.cluster import ClusterOptions, run_tasks
from mvbench.models.dense import DenseModel, crop_matrices
from mvbench.models.topdown import TopDownModel, iter_frames

if TYPE_CHECKING:
    from mvbench.cohort import Recording


@dataclasses.dataclass
class TeachSummary:
    written: int = 0
    kept: int = 0
    no_box: int = 0
    no_video: int = 0
    failed: list[str] = dataclasses.field(default_factory=list)  # a worker died twice running it
    devices: dict[str, int] = dataclasses.field(default_factory=dict)  # what ran the pose model → files
    warnings: list[str] = dataclasses.field(
        default_factory=list
    )  # boxes without rows, videos shorter than declared
    redone: int = 0  # cameras labelled afresh: their models or boxes changed


@dataclasses.dataclass(frozen=True)
class TeachModels:
    """The four model specs (``onnx:`` / ``torch:``, paths made absolute) and the depth task."""

    pose: str
    depth: str
    normals: str
    seg: str
    depth_task: str = "depth"

    def digest(self) -> str:
        """The four model files' content digests with the specs (what the labels depend on)."""
        from mvbench._digest import file_digest
        from mvbench.models.config import parse_pose_spec

        parts = [self.depth_task] + [
            f"{spec}={file_digest(parse_pose_spec(spec)[1])}"
            for spec in (self.pose, self.depth, self.normals, self.seg)
        ]
        return _digest.key("|".join(parts))

    def absolute(self) -> "TeachModels":
        from mvbench.models.config import absolute_model_spec

        return TeachModels(
            absolute_model_spec(self.pose),
            absolute_model_spec(self.depth),
            absolute_model_spec(self.normals),
            absolute_model_spec(self.seg),
            self.depth_task,
        )

    def build(self, device: str | None = None, threads: int | None = None) -> TeachNets:
        """The four models on ``device`` (``--device``; None: each spec's own)."""
        from mvbench.models.dense import load_dense
        from mvbench.models.device import parse_device
        from mvbench.models.source import load_pose_source

        if self.depth_task not in ("depth", "pointmap"):
            raise InputError(None, f"--depth-task must be depth or pointmap, got {self.depth_task!r}")
        dev = parse_device(device) if device else None
        more = f":threads={threads}" if threads else ""
        return TeachNets(
            load_pose_source(self.pose + more, device=dev),
            load_dense(self.depth_task, self.depth + more, dev),
            load_dense("normals", self.normals + more, dev),
            load_dense("seg", self.seg + more, dev),
        )


@dataclasses.dataclass(frozen=True)
class TeachNets:
    """The four models loaded (:meth:`TeachModels.build`): the Goliath-308 pose model and the
    depth, normals and segmentation models."""

    pose: TopDownModel
    depth: DenseModel
    normals: DenseModel
    seg: DenseModel


@dataclasses.dataclass(frozen=True)
class TeachSettings:
    """How the cache is labelled (``mvbench distill teach``'s options).

    Attributes:
        crop_hw: the label crop's height and width, px (the trainer's ``crop_hw``).
        mask_exclude: segmentation class ids not counted in the infant mask.
        stride: label the frames with ``frame_index % stride == 0``.
        force: redo labels that exist.
    """

    crop_hw: tuple[int, int] = (256, 192)
    mask_exclude: tuple[int, ...] = ()
    stride: int = 10
    force: bool = False


@dataclasses.dataclass(frozen=True)
class TeachJob:
    """One recording and camera: all a worker needs (paths absolute)."""

    recording: Recording
    camera: str
    video: str
    out: str
    models: TeachModels
    boxes: str
    device: str | None
    settings: TeachSettings
    threads: int | None = None
    inputs: str = ""  # the camera's stamp (module docstring)


STAMP = ".inputs"


def teach_labels(
    nets: TeachNets,
    images: UInt8[np.ndarray, "N H W 3"],
    bbox: np.ndarray,
    crop_hw: tuple[int, int] = (256, 192),
    mask_exclude: Sequence[int] = (),
    det_score: np.ndarray | None = None,
) -> list[TeacherLabel | None]:
    """Labels for N frames (``images``, ``bbox [N, 4]``, optional ``det_score [N]``, else 1) from
    the four models; None where the box is NaN."""
    pose, depth, normals, seg = nets.pose, nets.depth, nets.normals, nets.seg
    H, W = crop_hw
    ok = np.isfinite(bbox).all(axis=1)
    out: list[TeacherLabel | None] = [None] * len(bbox)
    if not ok.any():
        return out
    idx = np.flatnonzero(ok)
    imgs = [images[i] for i in idx]
    b = bbox[idx]
    kp = pose.infer(imgs, b)  # [n, J, 3] image px
    kp = convert(kp, pose.config.layout, "goliath308")
    kp[..., 2] = np.nan_to_num(kp[..., 2])
    M = crop_matrices(b, (W, H))
    kp[..., :2] = apply_affine(M, kp[..., :2].astype(np.float64))
    d = depth.infer(imgs, b, crop_hw)
    n = normals.infer(imgs, b, crop_hw)
    s = seg.infer(imgs, b, crop_hw)
    mask = (s != 0) & ~np.isin(s, np.asarray(tuple(mask_exclude), np.int32))
    d = np.where(mask, d, np.nan)
    n = np.where(mask[..., None], n, 0.0)
    full_px_per_crop_px = 1.0 / (M[:, 0, 0] * M[:, 1, 1])
    for k, i in enumerate(idx):
        fh, fw = images[i].shape[:2]
        x0, y0, x1, y1 = b[k]
        out[i] = TeacherLabel(
            keypoints=kp[k],
            depth=d[k],
            normals=n[k],
            segmentation=s[k],
            mask=mask[k],
            det_score=1.0 if det_score is None else float(det_score[i]),
            bbox=b[k].astype(np.float32),
            mask_area_px=float(mask[k].sum() * full_px_per_crop_px[k]),
            touches_edge=bool(x0 <= 0 or y0 <= 0 or x1 >= fw - 1 or y1 >= fh - 1),
        )
    return out


_WORKER_MODELS: dict[tuple, tuple] = {}  # one set of models per worker process


def teach_file(
    job: TeachJob,
    built: tuple | None = None,
    on_frames: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """The task: label the sampled frames (``% stride``) of one video, keeping labels that exist
    unless ``force`` (the job's settings).

    Args:
        built: ``(nets, boxes)`` to use (in process); None builds them from the job, once per
            process.

    Returns:
        a status: ``ok``, ``written``, ``kept``, ``no_box``, ``device``; or ``ok`` False with an input
        error's ``path`` and ``problem``.
    """
    from mvbench.layouts import use_cohort_layouts
    from mvbench.models.boxes import resolve_boxes
    from mvbench.models.pipeline import box_array
    from mvbench.video import decode_ahead

    counts = {"written": 0, "kept": 0, "no_box": 0, "redone": 0}
    try:
        use_cohort_layouts(job.recording.session.cohort_root)
        if built is None:
            key = (job.models, job.boxes, job.device, job.threads)
            if key not in _WORKER_MODELS:
                _WORKER_MODELS.clear()
                models = job.models.build(job.device, job.threads)
                from mvbench.models.device import parse_device

                dev = parse_device(job.device) if job.device else None
                _WORKER_MODELS[key] = (models, resolve_boxes(job.boxes, dev))
            built = _WORKER_MODELS[key]
        nets, boxes = built
        settings = job.settings
        rec, cam = job.recording, job.camera
        stamp = label_path(job.out, rec, cam, 0).parent / STAMP
        old = stamp.read_text(encoding="utf-8").strip() if stamp.is_file() else None
        fresh = settings.force or (
            old is not None and old != job.inputs
        )  # changed models or boxes: label afresh
        counts["redone"] = int(old is not None and old != job.inputs and not settings.force)
        box_fn = boxes.for_camera(rec, cam)
        batch = max(nets.pose.config.batch, 1)
        chunk: list = []

        def flush() -> None:
            frames = np.array([f for f, _ in chunk])
            images = [im for _, im in chunk]
            b, several = box_array(box_fn(frames, images), len(frames), job.boxes)
            if several:
                raise InputError(
                    job.boxes,
                    "gives several people per frame; the teacher cache labels the subject: "
                    "use --boxes triangulated:SOURCE (the subject's 3D reference) or a "
                    "single-person keypoints:SOURCE",
                )
            labels = teach_labels(
                nets,
                images,
                b[:, 0, :4],
                settings.crop_hw,
                settings.mask_exclude,
                det_score=b[:, 0, 4] if b.shape[-1] > 4 else None,
            )
            for f, label in zip(frames, labels):
                if label is None:
                    counts["no_box"] += 1
                else:
                    write_label(job.out, rec, cam, int(f), label)
                    counts["written"] += 1
            if on_frames is not None:
                on_frames(len(frames))
            chunk.clear()

        from mvbench.video import frame_count, short_video_warning

        n = frame_count(job.video)  # a container that does not declare its length is read to its end
        wanted = np.arange(0, n if n > 0 else 10**7, settings.stride)
        frames = iter_frames(
            job.video, wanted, backend=nets.pose.config.video, threads=nets.pose.config.video_threads
        )
        decoded = []
        with contextlib.closing(decode_ahead(frames, depth=batch)) as ahead:
            for f, image in ahead:
                decoded.append(f)
                if not fresh and label_path(job.out, rec, cam, f).is_file():
                    counts["kept"] += 1
                    continue
                chunk.append((f, image))
                if len(chunk) >= batch:
                    flush()
        if chunk:
            flush()
        if job.inputs:
            from mvbench import _atomic

            _atomic.write_text(stamp, job.inputs + "\n")
        short = short_video_warning(job.video, n, wanted, np.asarray(decoded, dtype=np.int64))
    except InputError as exc:
        return {"ok": False, "path": exc.path, "problem": exc.problem}
    return {"ok": True, **counts, "device": nets.pose.device_used, "short": short}


def teach_cohort(
    cohort_path: str | os.PathLike,
    out: str | os.PathLike,
    models: TeachModels,
    boxes: str,
    *,
    settings: TeachSettings = TeachSettings(),
    device: str | None = None,
    cluster: ClusterOptions = ClusterOptions(),
    on_frames: Callable[[int], None] | None = None,
) -> TeachSummary:
    """Write the cache for every recording and camera with a video (sampled frames, ``% stride``).

    Resumable: a frame whose label file exists is kept unless ``force``.

    Args:
        models: the four specs; boxes: ``--boxes`` (one person per frame, module docstring).
        settings: the crop, the excluded classes, the stride and ``force``.
        device: ``--device``; cluster: where the tasks run.

    Raises:
        InputError: a bad spec, boxes or video, boxes with several people per frame.
    """
    from mvbench._outputs import check_output
    from mvbench.models.boxes import absolute_boxes, resolve_boxes
    from mvbench.models.device import parse_device

    cohort = load_cohort(cohort_path)
    check_output(out, "--out", "dir", inputs=[cohort_path])
    models = models.absolute()
    boxes = absolute_boxes(boxes)
    built = None
    if cluster.in_process:
        built = (models.build(device), resolve_boxes(boxes, parse_device(device) if device else None))
        box_source = built[-1]
    else:
        from mvbench.models.config import parse_pose_spec

        for spec in (models.pose, models.depth, models.normals, models.seg):  # fail before any work
            path = Path(parse_pose_spec(spec)[1])
            if not path.is_file():
                raise InputError(path, "model not found")
        box_source = resolve_boxes(boxes)
    summary = TeachSummary()
    settings = dataclasses.replace(
        settings,
        crop_hw=tuple(settings.crop_hw),
        stride=int(settings.stride),
        mask_exclude=tuple(int(c) for c in settings.mask_exclude),
    )
    label_inputs = f"{models.digest()}|crop={settings.crop_hw}|exclude={settings.mask_exclude}"
    check = getattr(box_source, "check_cohort", None)  # a boxes CSV: names that match, rows for every camera
    if callable(check):
        summary.warnings += check(
            [(r, c) for r in cohort.recordings for c in r.session.cameras if r.video_path(c).exists()]
        )
    todo = []
    for rec in cohort.recordings:
        for cam in rec.session.cameras:
            video = rec.video_path(cam)
            if not video.exists():
                summary.no_video += 1
                continue
            inputs = _digest.key(f"{label_inputs}|{box_source.name}:{box_source.fingerprint(rec, cam)}")
            todo.append(
                TeachJob(
                    rec,
                    cam,
                    str(video.absolute()),
                    str(Path(out).absolute()),
                    models,
                    boxes,
                    device,
                    settings,
                    cluster.threads_per_task(),
                    inputs,
                )
            )

    def collect(job: TeachJob, status: dict) -> None:
        if not status["ok"]:
            raise InputError(status["path"], status["problem"])
        summary.written += status["written"]
        summary.kept += status["kept"]
        summary.no_box += status["no_box"]
        summary.redone += status.get("redone", 0)
        if status.get("short"):
            summary.warnings.append(status["short"])
        summary.devices[status["device"]] = summary.devices.get(status["device"], 0) + 1

    task = (lambda job: teach_file(job, built, on_frames)) if cluster.in_process else teach_file
    failed = run_tasks(task, todo, cluster, collect, label="mvbench-teach")
    summary.failed = [
        f"{f.job.recording.id}/{f.job.camera} (its worker died {f.attempts} times)" for f in failed
    ]
    return summary
