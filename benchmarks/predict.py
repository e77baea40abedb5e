"""Frames/s of the top-down 2D pipeline (`mvbench predict`, `onnx:` sources).

Two test-built ONNX models at a 256×192 crop: ``trivial`` (an average pool: what remains is the
toolkit's own cost — video decoding, crop warps, normalisation, decoding, inverse affine) and
``conv`` (random-weight conv net of ~1.9 GFLOP per crop, about RTMPose-m's compute), each at
several batch sizes, interleaved rep by rep so machine load hits all alike. Also the video decoding
alone and the model alone (inference on a ready batch), to split the cost.

Usage: ``python benchmarks/predict.py [--frames 48] [--size 1920x1080] [--batches 1 8 32] [--reps 3]
[--provider auto|cpu|cuda]``
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from mvbench.models import testmodels as tm
from mvbench.models.onnx_runner import OnnxRunner
from mvbench.models.source import load_pose_source
from mvbench.models.topdown import iter_frames

NORM = "rgb:mean=123.675,116.28,103.53:std=58.395,57.12,57.375"


def make_video(tmp: Path, T: int, size: tuple[int, int]):
    W, H = size
    t = np.arange(T)
    centre = np.stack([W / 2 + 50 * np.sin(t / 7), H / 2 + 30 * np.cos(t / 5)], -1)
    frames = tm.spot_frames(centre[:, None], [(0, 0, 255)], size, sigma_px=8)
    video = tm.write_video(tmp / "bench.mp4", frames)
    box = np.concatenate([centre - [150, 250], centre + [150, 250]], -1)
    return video, box


def time_it(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--provider", default="auto")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    tmp = Path(tempfile.mkdtemp())
    video, box = make_video(tmp, args.frames, size)
    paths = {"trivial": tm.trivial_model(tmp / "trivial.onnx", 17, (192, 256)),
             "conv": tm.conv_model(tmp / "conv.onnx", 17, (192, 256))}
    models = {(name, b): load_pose_source(f"onnx:{p}:layout=coco17:batch={b}:provider={args.provider}:{NORM}")
              for name, p in paths.items() for b in args.batches}
    box_fn = lambda f, images=None: box[f]  # noqa: E731
    runners = {name: OnnxRunner(p, args.provider) for name, p in paths.items()}
    x = np.random.default_rng(0).standard_normal((max(args.batches), 3, 256, 192)).astype(np.float32)
    for m in models.values():  # warm up sessions
        m.infer(np.zeros((1, size[1], size[0], 3), np.uint8), box[:1])
    times: dict[str, list[float]] = {}
    for _ in range(args.reps):
        times.setdefault("decode", []).append(time_it(lambda: sum(1 for _ in iter_frames(video))))
        for name, r in runners.items():
            for b in args.batches:
                times.setdefault(f"model-only {name} b{b}", []).append(
                    time_it(lambda: [r(x[:b]) for _ in range(-(-args.frames // b))]))
        for (name, b), m in models.items():
            times.setdefault(f"pipeline {name} b{b}", []).append(time_it(lambda: m.run_video(video, box_fn)))
    result = {k: round(args.frames / float(np.median(v)), 1) for k, v in times.items()}
    print(json.dumps(dict(frames_per_s=result, frames=args.frames, video=args.size, crop="256x192",
                          providers=runners["conv"].providers, reps=args.reps,
                          load=os.getloadavg(), cpus=os.cpu_count()), indent=1))


if __name__ == "__main__":
    main()
