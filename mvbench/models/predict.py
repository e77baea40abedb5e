"""Run a top-down 2D model over a cohort's videos into a keypoint source (``mvbench predict``).

For every recording and camera with ``videos/<camera>.mp4`` one task writes
``keypoints/<out_source>/<camera>.npz`` (``docs/predict.md``): the single-person form when the box
source gives one box per frame, else the several-people form with every box a person slot; ``bbox``
= the boxes used, ``box_score`` = the box source's scores where it has them, ``model`` = the spec
and frame choice, ``inputs`` = a digest of the model file's and the boxes' content.

Tasks run in this process or on a Dask cluster (:mod:`mvbench.models.cluster`); each writes its file
atomically and returns a status, so an interrupted run leaves only whole files. Resumable per file:
a file written by the same spec and frame choice from the same inputs is kept; one from the same
spec whose model file or boxes changed is redone; one from another spec is an error unless ``force``.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from mvbench import _atomic
from mvbench._lock import writer_lock
from mvbench.cohort import load_cohort
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet, validate
from mvbench.models.config import absolute_model_spec
from mvbench.models.cluster import ClusterOptions, run_tasks
from mvbench.video import frame_count, short_video_warning

if TYPE_CHECKING:
    from mvbench.cohort import Cohort, Recording
    from mvbench.models.device import Device
    from mvbench.models.topdown import TopDownModel


@dataclasses.dataclass
class PredictSummary:
    written: list[Path] = dataclasses.field(default_factory=list)
    kept: list[Path] = dataclasses.field(default_factory=list)
    redone: list[Path] = dataclasses.field(default_factory=list)  # same spec, changed model file or boxes
    no_video: list[str] = dataclasses.field(default_factory=list)
    failed: list[str] = dataclasses.field(default_factory=list)  # a worker died twice running it
    warnings: list[str] = dataclasses.field(
        default_factory=list
    )  # boxes without rows, videos shorter than declared
    frames: int = 0
    devices: dict[str, int] = dataclasses.field(default_factory=dict)  # what ran the model → files


@dataclasses.dataclass(frozen=True)
class PredictJob:
    """One (recording, camera) file: all a worker needs, as plain values (paths absolute)."""

    recording: Recording
    camera: str
    video: str
    out: str
    model: str
    boxes: str | None
    device: str | None
    frames: str
    stride: int
    n_frames: int
    stamp: str
    inputs: str
    threads: int | None = None


@dataclasses.dataclass(frozen=True)
class PredictOptions:
    """How :func:`predict_cohort` runs (``mvbench predict``'s options besides the cluster).

    Attributes:
        boxes: ``--boxes`` (:mod:`mvbench.models.boxes`; None: the spec's ``boxes=``).
        device: ``--device`` (:mod:`mvbench.models.device`; None: the spec's own settings).
        frames: ``sampled`` (frame_index % stride == 0, what ``mvbench evaluate`` scores) or ``all``.
        stride: the sampling stride of ``frames="sampled"``, frames.
        force: redo the files that exist (else a file from the same spec and inputs is kept, one from
            another spec is an error).
        wait: when another ``predict`` into the same ``out_source`` of this cohort runs, wait for it
            (default: raise naming it).
    """

    boxes: str | None = None
    device: str | None = None
    frames: str = "sampled"
    stride: int = 10
    force: bool = False
    wait: bool = False


@dataclasses.dataclass(frozen=True)
class PredictHooks:
    """What :func:`predict_cohort` tells its caller (each None: nothing).

    Attributes:
        on_model: called with the model built here (in process: the one that runs).
        on_start: called with the total number of frames to run (for a progress bar).
        on_frames: called with a number of frames as they finish.
        on_file: called with each camera done (``subject/session/recording/camera``).
    """

    on_model: Callable[[TopDownModel], None] | None = None
    on_start: Callable[[int], None] | None = None
    on_frames: Callable[[int], None] | None = None
    on_file: Callable[[str], None] | None = None


@dataclasses.dataclass(frozen=True)
class _Model:
    """The model as :func:`predict_cohort` resolved it: its absolute ``spec`` and ``boxes`` spec,
    the ``box_source``, the weights' content digest ``weights``, the ``stamp`` its files record and
    the model ``built`` in this process (None: only the workers build it)."""

    spec: str
    boxes: str | None
    box_source: Any
    weights: str
    stamp: str
    built: TopDownModel | None


def jobs(cohort: Cohort) -> list[tuple[Recording, str]]:
    """``(recording, camera)`` pairs of the cohort, in study order."""
    return [(rec, cam) for rec in cohort.recordings for cam in rec.session.cameras]


def build_model(spec: str, boxes: str | None = None, device: Device | None = None) -> TopDownModel:
    """The :class:`~mvbench.models.topdown.TopDownModel` of ``--model`` (``onnx:``, ``torch:`` or a
    ``module:`` factory returning one), with ``--boxes`` (None: the spec's own) on ``device``.

    Raises:
        InputError: a bad spec or boxes, or a factory that gives something else.
    """
    from mvbench.models.boxes import resolve_boxes

    if spec.startswith(("onnx:", "torch:")):
        from mvbench.models.source import load_pose_source

        return load_pose_source(spec, boxes=resolve_boxes(boxes, device) if boxes else None, device=device)
    from mvbench.sources import resolve

    source = resolve(spec)
    model = getattr(source, "inner", source)
    if not callable(getattr(model, "process_video", None)):
        raise InputError(
            None,
            f"--model {spec!r}: predict runs onnx:, torch: or a module: factory that "
            f"returns a mvbench.models.TopDownModel",
        )
    if boxes:
        model.boxes = resolve_boxes(boxes, device)
    model.spec = model.spec or spec
    return model


_WORKER_MODEL: dict[tuple, TopDownModel] = {}  # one model per worker process, rebuilt when the key changes


def _model_for(job: PredictJob) -> TopDownModel:
    from mvbench.models.device import parse_device

    key = (job.model, job.boxes, job.device, job.threads, job.inputs.split("|")[0])
    if key not in _WORKER_MODEL:
        _WORKER_MODEL.clear()
        spec = job.model
        if job.threads and spec.startswith(("onnx:", "torch:")):
            spec = f"{spec}:threads={job.threads}"  # the last value of a key wins
        _WORKER_MODEL[key] = build_model(spec, job.boxes, parse_device(job.device) if job.device else None)
    return _WORKER_MODEL[key]


def predict_file(
    job: PredictJob, model: TopDownModel | None = None, on_frames: Callable[[int], None] | None = None
) -> dict[str, Any]:
    """The task: run the model on one video and write its keypoint file atomically.

    Args:
        model: the model to use (in process); None builds it from the job, once per process.

    Returns:
        a status: ``ok``, ``frames``, ``device`` (what ran the model), ``gpus`` (the worker's
        ``CUDA_VISIBLE_DEVICES``), ``host``, ``seconds``; or ``ok`` False with the input error's
        ``path`` and ``problem`` (an InputError itself does not cross process boundaries).
    """
    t0 = time.perf_counter()
    try:
        from mvbench.layouts import use_cohort_layouts

        use_cohort_layouts(job.recording.session.cohort_root)
        model = model if model is not None else _model_for(job)
        out = Path(job.out)
        _atomic.remove_stale(out.parent, recursive=False)  # left by a worker killed mid-write
        n = job.n_frames
        # a container that does not declare its length is read to its end
        wanted = None if job.frames == "all" else np.arange(0, n if n > 0 else 10**7, job.stride)
        r = model.process_video(
            job.video, model.boxes.for_camera(job.recording, job.camera), wanted, on_batch=on_frames
        )
        if r is None:
            raise InputError(job.video, "no frame could be decoded (empty or unreadable video)")
        layout = model.config.layout
        if r.multi:
            kp = KeypointSet(r.keypoints, r.frame_index, layout, bbox=r.boxes)
        else:
            kp = KeypointSet(r.keypoints[:, 0], r.frame_index, layout, bbox=r.boxes[:, 0])
        validate(kp, out)
        short = short_video_warning(job.video, n, wanted, r.frame_index)
        extra = {} if r.scores is None else {"box_score": r.scores if r.multi else r.scores[:, 0]}
        _atomic.save_npz(
            out,
            keypoints=kp.keypoints.astype(np.float32),
            frame_index=kp.frame_index,
            layout=np.array(layout),
            bbox=kp.bbox.astype(np.float32),
            **extra,
            model=np.array(job.stamp),
            inputs=np.array(job.inputs),
        )
    except InputError as exc:
        return {"ok": False, "path": exc.path, "problem": exc.problem}
    return {
        "ok": True,
        "out": job.out,
        "frames": len(r.frame_index),
        "device": model.device_used,
        "short": short,
        "gpus": os.environ.get("CUDA_VISIBLE_DEVICES"),
        "host": socket.gethostname(),
        "seconds": time.perf_counter() - t0,
    }


def _stamp(spec: str, frames: str, stride: int) -> str:
    return f"{spec} | frames={frames}" + (f" stride={stride}" if frames == "sampled" else "")


def _existing(path: Path) -> tuple[str, str] | None:
    """``(model stamp, inputs digest)`` of a file written earlier (``""`` where absent), or None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return (
                str(z["model"]) if "model" in z.files else "",
                str(z["inputs"]) if "inputs" in z.files else "",
            )
    except Exception:  # noqa: BLE001 - an unreadable old file is simply redone
        return None


def _model_digest(spec: str, model: TopDownModel | None) -> str:
    """The content digest of the model's weights (its runner's fingerprint, or the spec's file)."""
    if model is not None:
        return str(getattr(model.runner, "fingerprint", ""))
    from mvbench._digest import file_digest
    from mvbench.models.config import parse_pose_spec

    kind, path, _ = parse_pose_spec(spec)
    if not Path(path).is_file():
        raise InputError(path, f"{'ONNX' if kind == 'onnx' else 'torch'} model not found")
    return file_digest(path)


def predict_cohort(
    cohort_path: str | Path,
    model: str,
    out_source: str,
    options: PredictOptions = PredictOptions(),
    *,
    cluster: ClusterOptions = ClusterOptions(),
    hooks: PredictHooks = PredictHooks(),
) -> PredictSummary:
    """Run ``model`` (a ``--model`` spec) over a cohort, in process or on a cluster.

    Args:
        options: the boxes, device, frames, ``force`` and ``wait`` (:class:`PredictOptions`).
        cluster: where the tasks run.
        hooks: the callbacks for a progress bar (:class:`PredictHooks`).

    Raises:
        InputError: an unreadable video, a model whose outputs don't match its layout, an output
            file made by another spec (without ``force``), missing person boxes, an output folder
            that cannot be written or that is the boxes' own source, another run writing it.
    """
    from mvbench.models.device import parse_device

    boxes, device, frames, stride = options.boxes, options.device, options.frames, options.stride
    if frames not in ("sampled", "all"):
        raise InputError(None, f"--frames must be sampled or all, got {frames!r}")
    if not out_source or "/" in out_source or out_source.startswith("."):
        raise InputError(None, f"--out-source must be a plain folder name, got {out_source!r}")
    dev = parse_device(device) if device else None
    cohort = load_cohort(cohort_path)  # registers COHORT/layouts/, which the model's layout may be
    spec = absolute_model_spec(model)
    boxes_spec = None
    if boxes:
        from mvbench.models.boxes import absolute_boxes

        boxes_spec = absolute_boxes(boxes)
    local = cluster.in_process or spec.startswith("module:")
    # on a cluster the driver does not load the weights (only the workers run them, maybe on GPUs)
    built = (
        build_model(spec, boxes_spec, dev if cluster.in_process else parse_device("cpu")) if local else None
    )
    if built is not None:
        built.n_joints  # noqa: B018 - an unknown layout fails here, before any work
        if hooks.on_model is not None:
            hooks.on_model(built)
    box_source = built.boxes if built is not None else _boxes_of(spec, boxes_spec)
    weights = _model_digest(spec, built)
    stamp = _stamp(spec, frames, stride)
    _check_outputs(cohort, out_source, box_source)
    summary = PredictSummary()
    summary.warnings += _box_coverage(cohort, box_source)
    resolved = _Model(spec, boxes_spec, box_source, weights, stamp, built)
    with writer_lock(
        cohort.path,
        "mvbench predict",
        wait=options.wait,
        name=f".mvbench.predict-{out_source}.lock",
        what=f"keypoints/{out_source}/ of {cohort.path}",
    ):
        return _predict(cohort, out_source, resolved, options, cluster, hooks, summary)


def _check_outputs(cohort: Cohort, out_source: str, box_source) -> None:
    """Every ``keypoints/<out_source>/`` folder writable and not the boxes' own source."""
    from mvbench._outputs import check_output

    from mvbench.models.boxes import KeypointBoxes

    if isinstance(box_source, KeypointBoxes) and box_source.source == out_source:
        raise InputError(
            None,
            f"--out-source {out_source} is the source the boxes are read from "
            f"(--boxes keypoints:{out_source}): its files would be overwritten while "
            f"they are read; choose another --out-source",
        )
    for rec in cohort.recordings:
        if (rec.path / "videos").is_dir():
            check_output(rec.path / "keypoints" / out_source, "--out-source", "dir")


def _box_coverage(cohort: Cohort, box_source) -> list[str]:
    """The box source's warnings about the cohort (a boxes CSV's recordings and cameras without a row)."""
    check = getattr(box_source, "check_cohort", None)
    if not callable(check):
        return []
    pairs = [(rec, cam) for rec, cam in jobs(cohort) if rec.video_path(cam).exists()]
    return check(pairs)


def _predict(
    cohort: Cohort,
    out_source: str,
    model: _Model,
    options: PredictOptions,
    cluster: ClusterOptions,
    hooks: PredictHooks,
    summary: PredictSummary,
) -> PredictSummary:
    """The jobs of :func:`predict_cohort`, under the output's writer lock."""
    box_source, stamp, frames, stride = model.box_source, model.stamp, options.frames, options.stride
    on_frames, on_file = hooks.on_frames, hooks.on_file
    todo: list[PredictJob] = []
    for rec, cam in jobs(cohort):
        video, out = rec.video_path(cam), rec.keypoint_path(out_source, cam)
        if not video.exists():
            summary.no_video.append(f"{rec.id}/{cam}")
            continue
        inputs = f"{model.weights}|{box_source.name}:{box_source.fingerprint(rec, cam)}"
        if out.exists() and not options.force:
            old = _existing(out)
            if old is not None and old[0] == stamp and old[1] == inputs:
                summary.kept.append(out)
                continue
            if old is not None and old[0] != stamp:
                raise InputError(
                    out,
                    f"exists, written by {old[0] or 'another tool'!r}, not {stamp!r} "
                    f"(use --force or another --out-source)",
                )
            if old is not None:
                summary.redone.append(out)
        todo.append(
            PredictJob(
                rec,
                cam,
                str(video.absolute()),
                str(out.absolute()),
                model.spec,
                model.boxes,
                options.device,
                frames,
                int(stride),
                frame_count(video),
                stamp,
                inputs,
                cluster.threads_per_task(),
            )
        )
    if hooks.on_start is not None:
        hooks.on_start(sum(j.n_frames if frames == "all" else -(-j.n_frames // stride) for j in todo))

    def collect(job: PredictJob, status: dict) -> None:
        if not status["ok"]:
            raise InputError(status["path"], status["problem"])
        summary.written.append(Path(job.out))
        summary.frames += status["frames"]
        if status.get("short"):
            summary.warnings.append(status["short"])
        where = status["device"] + (f" (CUDA_VISIBLE_DEVICES={status['gpus']})" if status.get("gpus") else "")
        summary.devices[where] = summary.devices.get(where, 0) + 1
        if on_frames is not None and not cluster.in_process:
            on_frames(status["frames"])
        if on_file is not None:
            on_file(f"{job.recording.id}/{job.camera}")

    if cluster.in_process:
        task = lambda job: predict_file(job, model.built, on_frames)  # noqa: E731 - the same task, this model
    else:
        task = predict_file
    failed = run_tasks(task, todo, cluster, collect, label="mvbench-predict")
    summary.failed = [
        f"{f.job.recording.id}/{f.job.camera} (its worker died {f.attempts} times)" for f in failed
    ]
    return summary


def _boxes_of(spec: str, boxes: str | None):
    """The box source of a spec (``--boxes``, else its ``boxes=``), for the inputs digest."""
    from mvbench.models.boxes import resolve_boxes
    from mvbench.models.config import parse_pose_spec

    return resolve_boxes(boxes or parse_pose_spec(spec)[2].boxes, None)
