"""Time ``mvbench evaluate`` on a synthetic cohort at a scaled fraction of the study's size.

The study cohort: 173 recordings × 8 cameras × ~180 sampled frames × 308 keypoints ≈ 77 M reference
detections. This writes ``--recordings`` recordings of that shape (1800 frames each, every 10th
scored, files holding all frames as real data would), then times three passes:

1. cold: reference triangulated and two models scored (``sapiens`` as a model, ``sam3d-sim``);
2. new model: the cached reference reused, one more model scored;
3. resume: everything cached.

and reports reference detections per second and the projected time for the full cohort.

    python benchmarks/evaluate.py --recordings 4 [--workers 2] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

FULL_RECORDINGS, FULL_CAMERAS, FULL_FRAMES, KEYPOINTS = 173, 8, 180, 308
FULL_DETECTIONS = FULL_RECORDINGS * FULL_CAMERAS * FULL_FRAMES * KEYPOINTS


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=4)
    ap.add_argument("--cameras", type=int, default=FULL_CAMERAS)
    ap.add_argument("--frames", type=int, default=FULL_FRAMES * 10, help="frames per recording (every 10th scored)")
    ap.add_argument("--workers", type=int, default=None, help="Dask local cluster workers (default in-process)")
    ap.add_argument("--keep", type=Path, default=None, help="write the cohort here and keep it")
    args = ap.parse_args(argv)

    from mvbench.evaluate import run_evaluation
    from mvbench.synth import SynthConfig, write_cohort

    work = Path(tempfile.mkdtemp(prefix="mvbench-bench-"))
    cohort = args.keep or work / "cohort"
    try:
        t0 = time.perf_counter()
        if not (cohort / "cohort.toml").exists():
            write_cohort(cohort, SynthConfig(subjects=args.recordings, train_subjects=0, sessions_per_subject=1,
                                             recordings_per_session=1, frames=args.frames, cameras=args.cameras),
                         overwrite=True)
        t_gen = time.perf_counter() - t0
        sampled = len(range(0, args.frames, 10))
        detections = args.recordings * args.cameras * sampled * KEYPOINTS
        out = work / "out"
        kw = dict(workers=args.workers, progress=False, warn=lambda s: None)
        passes = [("cold: reference + 2 models", ["keypoints:sapiens", "keypoints:sam3d-sim"]),
                  ("new model, cached reference", ["keypoints:sapiens", "keypoints:sam3d-sim", "again=keypoints:sam3d-sim"]),
                  ("resume, all cached", ["keypoints:sapiens", "keypoints:sam3d-sim", "again=keypoints:sam3d-sim"])]
        print(f"cohort: {args.recordings} recordings × {args.cameras} cameras × {sampled} sampled frames × "
              f"{KEYPOINTS} keypoints = {detections / 1e6:.2f} M reference detections "
              f"({detections / FULL_DETECTIONS:.1%} of the study's {FULL_DETECTIONS / 1e6:.0f} M); generated in {t_gen:.1f} s")
        print(f"mode: {'Dask LocalCluster, %d workers' % args.workers if args.workers else 'in-process'}; "
              f"CPUs visible: {os.cpu_count()}")
        print("| pass | wall s | s / recording | M detections / s | projected full cohort |")
        print("| --- | --- | --- | --- | --- |")
        for name, models in passes:
            t0 = time.perf_counter()
            ev = run_evaluation(cohort, models, out, **kw)
            dt = time.perf_counter() - t0
            rate = detections / dt
            print(f"| {name} ({ev.n_references_built} refs built) | {dt:.2f} | {dt / args.recordings:.2f} | "
                  f"{rate / 1e6:.2f} | {FULL_DETECTIONS / rate / 60:.1f} min |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
