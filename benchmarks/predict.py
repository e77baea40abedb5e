"""Frames/s of the top-down 2D pipeline (`mvbench predict`, `onnx:` sources), against the same run's
model-only and decode-only rates, and `mvbench predict --workers 1` against `--workers 2`.

Two test-built ONNX models at a 256×192 crop: ``trivial`` (an average pool: what remains is the
toolkit's own cost — video decoding, crop warps, normalisation, decoding, inverse affine) and
``conv`` (random-weight conv net of ~1.9 GFLOP per crop, about RTMPose-m's compute), each at
several batch sizes. Per configuration, interleaved rep by rep so machine load hits all alike:

- ``decode <reader>``: the video decoded to BGR frames alone (OpenCV and PyAV, library threads / 1);
- ``model-only <model> b<B>``: inference on a ready batch, repeated for as many crops as frames;
- ``sequential <model> b<B>``: decode a chunk, then crop and run it, in one thread (the pipeline
  before the threaded one, for reference);
- ``pipeline <model> b<B>``: ``TopDownModel.run_video`` (decode-ahead, prepare and inference
  threads; :mod:`mvbench.models.pipeline`).

``conv-1t`` is ``conv`` with one inference thread (``threads=1``): on 2 cores it leaves one to
decoding and cropping. Besides frames/s (wall time), ``cpu_ms_per_frame`` is the process's CPU time
(all threads) per frame: on a shared machine the wall time says how much of the cores this process
got, the CPU time how much work each configuration is.

``ratio`` = pipeline / min(model-only, decode-only of the reader the pipeline uses), per batch.
``--cohort-frames N`` (0 skips it) also times ``predict_cohort`` on a rendered synthetic cohort
in process, with ``--workers 1`` and ``--workers 2`` (wall time, the cluster's start included and
alone).

Usage: ``python benchmarks/predict.py [--frames 48] [--size 1920x1080] [--batches 1 8 32] [--reps 3]
[--device cpu|cuda|auto] [--video opencv|pyav] [--cohort-frames 120]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mvbench.models.device import parse_device
from mvbench.models.source import load_pose_source
from mvbench.models.topdown import iter_frames

# the test-built ONNX models live beside the tests (tests/models_util.py), not in the library:
# benchmarks run from a clone, so the tests folder is there to import from
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import models_util as tm  # noqa: E402

NORM = tm.IMAGENET
READERS = {
    "opencv": ("opencv", 0),
    "opencv-1thread": ("opencv", 1),
    "pyav": ("pyav", 0),
    "pyav-1thread": ("pyav", 1),
}


def make_video(tmp: Path, T: int, size: tuple[int, int]):
    W, H = size
    t = np.arange(T)
    centre = np.stack([W / 2 + 50 * np.sin(t / 7), H / 2 + 30 * np.cos(t / 5)], -1)
    frames = tm.spot_frames(centre[:, None], [(0, 0, 255)], size, sigma_px=8)
    video = tm.write_video(tmp / "bench.mp4", frames)
    box = np.concatenate([centre - [150, 250], centre + [150, 250]], -1)
    return video, box


def time_it(fn) -> tuple[float, float]:
    """``(wall s, CPU s of the whole process)`` of ``fn()``."""

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    c0, t0 = cpu(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, cpu() - c0


def sequential(model, video, box_fn) -> None:
    """Decode a chunk, then its crops and inference, in one thread."""
    B, chunk = model.config.batch, []
    for item in iter_frames(video):
        chunk.append(item)
        if len(chunk) == B:
            model.infer([im for _, im in chunk], box_fn(np.array([f for f, _ in chunk])))
            chunk = []
    if chunk:
        model.infer([im for _, im in chunk], box_fn(np.array([f for f, _ in chunk])))


def pipeline_bench(args, tmp: Path) -> dict:
    size = tuple(int(v) for v in args.size.split("x"))
    video, box = make_video(tmp, args.frames, size)
    conv = tm.conv_model(tmp / "conv.onnx", 17, (192, 256))
    paths = {
        "trivial": (tm.trivial_model(tmp / "trivial.onnx", 17, (192, 256)), ""),
        "conv": (conv, ""),
        "conv-1t": (conv, ":threads=1"),
    }
    device = parse_device(args.device)
    models = {
        (name, b): load_pose_source(
            f"onnx:{p}:layout=coco17:batch={b}:video={args.video}{more}:{NORM}", device=device
        )
        for name, (p, more) in paths.items()
        for b in args.batches
    }
    box_fn = lambda f, images=None: box[f]  # noqa: E731
    x = np.random.default_rng(0).standard_normal((max(args.batches), 3, 256, 192)).astype(np.float32)
    for m in models.values():  # warm up sessions
        m.infer(np.zeros((1, size[1], size[0], 3), np.uint8), box[:1])
    times: dict[str, list[tuple[float, float]]] = {}
    for _ in range(args.reps):
        for name, (backend, threads) in READERS.items():
            times.setdefault(f"decode {name}", []).append(
                time_it(lambda: sum(1 for _ in iter_frames(video, backend=backend, threads=threads)))
            )
        for (name, b), m in models.items():
            times.setdefault(f"model-only {name} b{b}", []).append(
                time_it(lambda: [m.runner(x[:b]) for _ in range(-(-args.frames // b))])
            )
            times.setdefault(f"sequential {name} b{b}", []).append(
                time_it(lambda: sequential(m, video, box_fn))
            )
            times.setdefault(f"pipeline {name} b{b}", []).append(time_it(lambda: m.run_video(video, box_fn)))
    fps = {k: round(args.frames / float(np.median([w for w, _ in v])), 1) for k, v in times.items()}
    cpu = {k: round(1000 * float(np.median([c for _, c in v])) / args.frames, 2) for k, v in times.items()}
    decode = fps[f"decode {args.video}"]
    ratio = {
        f"{name} b{b}": round(fps[f"pipeline {name} b{b}"] / min(fps[f"model-only {name} b{b}"], decode), 3)
        for name, b in models
    }
    best = {
        name: max((k for k in ratio if k.startswith(name + " ")), key=lambda k: fps[f"pipeline {k}"])
        for name in paths
    }
    return dict(
        frames_per_s=fps,
        cpu_ms_per_frame=cpu,
        ratio_to_min_model_decode=ratio,
        best_batch=best,
        device_used=models[("conv", args.batches[0])].device_used,
        frames=args.frames,
        video=args.size,
        crop="256x192",
        reps=args.reps,
    )


def cohort_bench(args, tmp: Path) -> dict:
    from mvbench.models.cluster import ClusterOptions
    from mvbench.models.predict import PredictOptions, predict_cohort
    from mvbench.synth import SynthConfig, write_cohort
    from mvbench.synth.video import render_cohort_videos

    write_cohort(
        tmp / "c",
        SynthConfig(
            subjects=1,
            train_subjects=0,
            recordings_per_session=2,
            frames=args.cohort_frames,
            cameras=4,
            image_size=(1280, 720),
            seed=3,
        ),
    )
    render_cohort_videos(tmp / "c")
    spec = f"onnx:{tm.conv_model(tmp / 'c_conv.onnx', 17, (192, 256))}:layout=coco17:batch=8:{NORM}"
    runs = {
        "in process": ClusterOptions(),
        "--workers 1": ClusterOptions(workers=1),
        "--workers 2": ClusterOptions(workers=2),
    }
    wall: dict[str, list[float]] = {}
    start: dict[str, list[float]] = {}
    for rep in range(args.reps):
        for label, options in runs.items():
            out = f"bench{rep}_{label.strip('-').replace(' ', '')}"
            t_start = {}
            if not options.in_process:
                from mvbench.models.cluster import local_cluster

                t0 = time.perf_counter()
                local_cluster(options.workers).close()  # the start alone, measured once per rep
                t_start = {"s": time.perf_counter() - t0}
            t0 = time.perf_counter()
            s = predict_cohort(
                tmp / "c", spec, out, PredictOptions(device=args.device, frames="all"), cluster=options
            )
            wall.setdefault(label, []).append(time.perf_counter() - t0)
            if t_start:
                start.setdefault(label, []).append(t_start["s"])
            for p in s.written:
                p.unlink()
    frames = 2 * 4 * args.cohort_frames
    med = {k: float(np.median(v)) for k, v in wall.items()}
    return dict(
        cohort=f"2 recordings × 4 cameras × {args.cohort_frames} frames, 1280×720, conv model, batch 8",
        wall_s={k: round(v, 2) for k, v in med.items()},
        frames_per_s={k: round(frames / v, 1) for k, v in med.items()},
        cluster_start_s={k: round(float(np.median(v)), 2) for k, v in start.items()},
        workers2_over_workers1=round(med["--workers 1"] / med["--workers 2"], 3),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--video", default="opencv", choices=("opencv", "pyav"))
    ap.add_argument("--cohort-frames", type=int, default=120)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        result = pipeline_bench(args, tmp)
        if args.cohort_frames:
            result["cohort"] = cohort_bench(args, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result.update(load=os.getloadavg(), cpus=os.cpu_count())
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
