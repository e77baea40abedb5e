"""Association benchmark: several people per camera matched across cameras and over time.

A synthetic 8-camera rig (the cohort's own), an infant on the mat and two adults beside it (the
infant's size and two adult-proportioned bodies), every camera detecting all three in random slot
order with 2 px noise, 10 % of joints dropped. Times, best of ``--repeat`` warm runs:

- ``association + tracking``: :func:`mvbench.people.identify` on ``[C, T, 3, 308, 3]`` (undistortion,
  per-frame association, tracks, re-identification, the subject rule);
- ``single-person triangulation``: the published robust triangulation of the same frames' subject
  detections (the 70 non-facial joints), what a single-person recording costs, in the same run.

Also checks the subject's slot against the truth. Usage:
``python benchmarks/association.py [--frames 2000] [--repeat 5]`` (prints Markdown).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from mvbench.layouts import joint_set  # noqa: E402
from mvbench.people import identify  # noqa: E402
from mvbench.skeleton import ADULT_LOG_SCALE, keypoints_world  # noqa: E402
from mvbench.synth import nominal_rig, sample_motion  # noqa: E402
from mvbench.synth.detections import project_rig  # noqa: E402
from mvbench.triangulation import triangulate  # noqa: E402

FPS = 30.0


def scene(frames: int, cameras: int = 8, seed: int = 0):
    """``(rig, people [C, T, 3, 308, 3], infant_slot [C, T])``."""
    rng = np.random.default_rng(seed)
    rig = nominal_rig(np.random.default_rng(seed + 1), cameras)
    bodies = []
    for b, (adult, offset) in enumerate([(False, (0, 0, 0)), (True, (850, 0, 0)), (True, (-300, 900, 0))]):
        pose = sample_motion(
            np.random.default_rng(seed + 10 + b), frames, FPS, log_scale=ADULT_LOG_SCALE if adult else None
        )
        pos, rot = pose.joints()
        bodies.append(keypoints_world(pos, rot, pose.log_scale, pose.expression) + np.asarray(offset, float))
    C, B = cameras, len(bodies)
    order = np.argsort(rng.random((C, frames, B)), axis=-1)  # order[..., b]: the slot of body b
    kp = np.full((C, frames, B, 308, 3), np.nan)
    kp[..., 2] = 0.0
    c_idx, t_idx = np.meshgrid(np.arange(C), np.arange(frames), indexing="ij")
    for b, body in enumerate(bodies):
        px, front = project_rig(rig, body)
        slot = order[..., b]
        kp[c_idx, t_idx, slot, :, :2] = np.where(front[..., None], px + rng.normal(0, 2.0, px.shape), np.nan)
        kp[c_idx, t_idx, slot, :, 2] = np.where(front, rng.uniform(0.6, 1.0, front.shape), 0.0)
    drop = rng.random(kp.shape[:4]) < 0.1
    kp[drop] = np.nan
    kp[..., 2][drop] = 0.0
    return rig, kp, order[..., 0]


def best_of(fn, repeat: int) -> float:
    fn()  # warm-up (compiles or loads the kernels)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rig, kp, truth = scene(args.frames)
    C, T, P = kp.shape[:3]
    frames = np.arange(T)
    ident = identify(rig, kp, "goliath308", frames, FPS)
    correct = float(np.mean(ident.subject_slot == truth))
    t_assoc = best_of(lambda: identify(rig, kp, "goliath308", frames, FPS), args.repeat)
    c, t = np.meshgrid(np.arange(C), np.arange(T), indexing="ij")
    subject = kp[c, t, np.maximum(ident.subject_slot, 0)][:, :, joint_set("nonfacial", "goliath308")]
    t_tri = best_of(lambda: triangulate(rig, subject, method="robust"), args.repeat)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"{C} cameras × {P} people × {T} frames, best of {args.repeat}\n"
    )
    print("| step | total s | ms per frame |")
    print("| --- | ---: | ---: |")
    print(f"| association + tracking (`mvbench.people.identify`) | {t_assoc:.3f} | {1e3 * t_assoc / T:.3f} |")
    print(
        f"| single-person triangulation of the same frames (70 joints, published method) | {t_tri:.3f} | "
        f"{1e3 * t_tri / T:.3f} |"
    )
    print(
        f"\nsubject slot correct in {correct:.2%} of camera-frames; tracks: "
        + ", ".join(f"{tr.id} ({tr.size_mm:.0f} mm, {tr.frames} frames)" for tr in ident.tracks)
    )


if __name__ == "__main__":
    main()
