"""Synthetic cohort benchmark: what a caregiver in view costs :func:`mvbench.synth.write_cohort`.

The full demo's cohort (10 held-out infants × 2 recordings × 8 cameras × 400 frames at 1920 × 1080,
16 single-camera training infants × 2 recordings) written with ``caregiver`` = 0 (the caregiver-free
cohort, the peer), 0.5 and 1 (every held-out recording). Per setting, the best of ``--repeat`` runs
(interleaved across the settings) of wall time and of this process's CPU time (user + system: a
loaded machine stretches wall time far more than CPU time), and the extra over the caregiver-free
run of the same process.

Usage: ``python benchmarks/synth_caregiver.py [--repeat 3] [--frames 400] [--subjects 10] [--train 16]``
(prints Markdown).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import tempfile
import time
from pathlib import Path

from mvbench.synth import SynthConfig, count_recordings, write_cohort


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def time_cohort(config: SynthConfig, out: Path) -> tuple[float, float]:
    """Wall and CPU seconds of one :func:`write_cohort` into the fresh directory ``out`` (removed after)."""
    c0, w0 = _cpu_s(), time.perf_counter()
    write_cohort(out, config)
    wall, cpu = time.perf_counter() - w0, _cpu_s() - c0
    shutil.rmtree(out)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--subjects", type=int, default=10)
    ap.add_argument("--train", type=int, default=16)
    ap.add_argument("--rates", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    args = ap.parse_args()
    base = dict(
        subjects=args.subjects,
        train_subjects=args.train,
        recordings_per_session=2,
        frames=args.frames,
        cameras=8,
        image_size=(1920, 1080),
        seed=0,
    )
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        on = {"caregiver": 1.0} if max(args.rates) > 0 else {}
        write_cohort(scratch / "warm", SynthConfig(subjects=1, train_subjects=1, frames=5, **on))  # warm-up
        # (no caregiver argument for 0: the same script times code from before the option, --rates 0)
        configs = [SynthConfig(**base, **({"caregiver": rate} if rate else {})) for rate in args.rates]
        times = [[] for _ in configs]
        for i in range(args.repeat):  # interleaved, so that a change in the machine's load hits every setting
            for k, cfg in enumerate(configs):
                times[k].append(time_cohort(cfg, scratch / f"c{i}_{k}"))
        rows = [(rate, min(w for w, _ in t), min(c for _, c in t)) for rate, t in zip(args.rates, times)]
    cfg = SynthConfig(**base)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
        f"{count_recordings(cfg)} recordings ({args.subjects} held-out × 2 × 8 cameras × {args.frames} "
        f"frames, "
        f"{args.train} training × 2 × 1 camera); best of {args.repeat}\n"
    )
    print("| caregiver | wall s | CPU s | wall vs 0 | CPU vs 0 |")
    print("| --- | --- | --- | --- | --- |")
    w0, c0 = rows[0][1], rows[0][2]
    for rate, wall, cpu in rows:
        print(
            f"| {rate:g} | {wall:.2f} | {cpu:.2f} | {100 * (wall / w0 - 1):+.0f} % "
            f"| {100 * (cpu / c0 - 1):+.0f} % |"
        )


if __name__ == "__main__":
    main()
