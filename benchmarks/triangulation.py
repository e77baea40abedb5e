"""Triangulation benchmark: mvbench's dlt / robust against aniposelib and Pose2Sim's algorithm.

Synthetic 8-camera ring rig with lens distortion, ≥ 20,000 points, 1 px Gaussian noise, with and
without 5 % gross outliers (20–200 px) that carry mid confidence (0.5–0.75; inliers 0.5–1.0).
Every mvbench DLT is the homogeneous one (as aniposelib's). Every method sees the same detections; times are the best of ``--repeat`` warm runs (after one
warm-up call; the methods interleaved round by round) on the same machine in one process; errors are 3D distances to the ground truth (mm).
mvbench's kernels run on all cores (numba ``prange``, ``NUMBA_NUM_THREADS`` to change);
aniposelib 0.8's triangulation is a jax-``vmap``'d per-point SVD (XLA CPU, free to use all cores).

Peers (``pip install mvbench[bench]``): aniposelib's ``CameraGroup.triangulate`` (unweighted DLT,
its own ``cv2.undistortPoints``, no confidence input) built in memory from our cameras; Pose2Sim's
best-camera-combination triangulation, re-implemented here from its documented algorithm (not its
code) because the package drags a GUI/OpenSim stack into the environment: likelihood-weighted DLT
over the cameras above its likelihood threshold (0.3), and while the mean reprojection error is
≥ 15 px, drop 1, 2, … cameras keeping the combination with the lowest error (≥ 2 cameras), with
the per-point Python loops of the original. It runs on ``--p2s-points`` of the points only.

Usage: ``python benchmarks/triangulation.py [--points 100000] [--repeat 20]`` (prints Markdown).
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from mvbench import Rig  # noqa: E402
from mvbench.synth.rig import ring_rig  # noqa: E402
from mvbench.triangulation import triangulate  # noqa: E402

# the oracle DLT is a test reference (tests/helpers.py), not library API: benchmarks run from a clone
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from helpers import triangulate_weighted  # noqa: E402


def make_rig(C=8, seed=0) -> Rig:
    """C cameras on a ring 3 m from the origin, 20–50° elevation, looking at it, 1920×1080."""
    return ring_rig(C, seed, dist=(-0.25, 0.08, 0.001, -0.001, -0.01), radius=3000.0, elevation=(0.35, 0.9))


def make_data(rig, n_points, outliers, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.normal(0, 300, (n_points, 3))
    px = rig.project(X) + rng.normal(0, 1.0, (len(rig), n_points, 2))
    conf = rng.uniform(0.5, 1.0, px.shape[:2])
    out = np.zeros(px.shape[:2], dtype=bool)
    if outliers:
        out = rng.random(px.shape[:2]) < 0.05
        ang = rng.uniform(0, 2 * np.pi, out.shape)
        mag = rng.uniform(20, 200, out.shape)
        px += out[..., None] * (mag[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1))
        conf = np.where(out, rng.uniform(0.5, 0.75, out.shape), conf)
    return X, np.concatenate([px, conf[..., None]], -1), out


# ---- Pose2Sim's best-camera search, re-implemented from its documentation ----------------------


def pose2sim_best_cameras(rig, kp, error_px=15.0, likelihood_threshold=0.3, min_cameras=2):
    """Per point: weighted homogeneous DLT (SVD) on undistorted pixels with P = K[R|t]; if the mean
    reprojection error over the used cameras is ≥ ``error_px``, try every combination with 1, 2, …
    cameras removed and keep the lowest-error one; NaN if none gets below the threshold."""
    C, N = kp.shape[:2]
    xy = rig.undistort(kp[..., :2])
    und_px = np.einsum("cij,cnj->cni", rig.K[:, :2, :2], xy) + rig.K[:, None, :2, 2]
    P = rig.P
    like = kp[..., 2]
    out = np.full((N, 3), np.nan)
    for n in range(N):
        cams = [c for c in range(C) if like[c, n] >= likelihood_threshold and np.isfinite(und_px[c, n]).all()]
        best = None
        for n_off in range(0, len(cams) - min_cameras + 1):
            cand = []
            for sub in itertools.combinations(cams, len(cams) - n_off):
                A = []
                for c in sub:
                    u, v = und_px[c, n]
                    A.append((P[c][0] - u * P[c][2]) * like[c, n])
                    A.append((P[c][1] - v * P[c][2]) * like[c, n])
                Q = np.linalg.svd(np.array(A))[2][-1]
                Q = Q[:3] / Q[3]
                proj = P[list(sub)] @ np.append(Q, 1.0)
                err = np.mean(np.linalg.norm(proj[:, :2] / proj[:, 2:3] - und_px[list(sub), n], axis=1))
                cand.append((err, Q))
            err, Q = min(cand, key=lambda e: e[0])
            if err < error_px:
                best = Q
                break
        if best is not None:
            out[n] = best
    return out


# ---- runner ----------------------------------------------------------------------------------


def aniposelib_group(rig):
    from aniposelib.cameras import Camera as ACamera, CameraGroup

    return CameraGroup(
        [
            ACamera(name=c.name, size=c.size, matrix=c.K, dist=c.dist, rvec=c.rvec, tvec=c.t)
            for c in rig.cameras
        ]
    )


def timed_round_robin(methods: dict, repeat: int) -> dict:
    """Best wall time of each method over ``repeat`` rounds, the methods interleaved within each
    round (so a slow spell of a shared machine hits every method alike) and 50 ms apart; returns
    ``{name: (seconds, result)}``. Each method is called once first (warm-up: JIT, cached kernels)."""
    best = {}
    for name, fn in methods.items():
        best[name] = (np.inf, fn())
    for _ in range(repeat):
        for name, fn in methods.items():
            time.sleep(0.05)  # let the previous method's worker threads (XLA's spin) go idle
            t0 = time.perf_counter()
            result = fn()
            dt = time.perf_counter() - t0
            if dt < best[name][0]:
                best[name] = (dt, result)
    return best


def machine() -> str:
    try:
        model = next(
            line.split(":", 1)[1].strip()
            for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()
            if line.startswith("Model name")
        )
    except (StopIteration, OSError):
        model = platform.processor()
    import numba

    return (
        f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}, "
        f"numba {numba.__version__} ({numba.get_num_threads()} threads for mvbench's kernels)"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100000)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--p2s-points", type=int, default=2000, help="points given to the (slow) Pose2Sim search")
    ap.add_argument("--no-peers", action="store_true")
    args = ap.parse_args(argv)

    rig = make_rig()
    cg = None if args.no_peers else aniposelib_group(rig)
    print(f"machine: {machine()}\n")
    print(
        f"{args.points} points × 8 cameras, 1 px noise, k1 ≈ −0.25 distortion; best of {args.repeat} warm runs, interleaved\n"
    )
    print("| data | method | points/s | mean 3D error (mm) | median (mm) | × oracle mean | failed |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    ratios = []
    for outliers in (False, True):
        X, kp, out = make_data(rig, args.points, outliers)
        methods = {
            "mvbench dlt": lambda: triangulate(rig, kp, method="dlt").points,
            "mvbench robust (published, default)": lambda: triangulate(rig, kp).points,
            "mvbench robust refine=True (adaptive σ_px)": lambda: triangulate(rig, kp, refine=True).points,
            "oracle DLT (told the outliers)": lambda: (
                triangulate_weighted(rig, kp, (~out).astype(float)).points
            ),
        }
        if cg is not None:
            methods["aniposelib CameraGroup.triangulate"] = lambda: cg.triangulate(kp[..., :2].copy())
            m = args.p2s_points
            methods[f"Pose2Sim best-cameras (re-impl., {m} pts)"] = lambda: pose2sim_best_cameras(
                rig, kp[:, :m]
            )
        p2s = {k: methods.pop(k) for k in [k for k in methods if "Pose2Sim" in k]}
        times = timed_round_robin(methods, args.repeat)
        for name, fn in p2s.items():  # per-point Python loops: timed once
            t0 = time.perf_counter()
            pts = fn()
            times[name] = (time.perf_counter() - t0, pts)
        rows, oracle = [], None
        for name, (dt, pts) in times.items():
            n = pts.shape[0]
            e = np.linalg.norm(pts - X[:n], axis=-1)
            rows.append((name, n / dt, np.nanmean(e), np.nanmedian(e), int(np.isnan(e).sum())))
            if name.startswith("oracle"):
                oracle = np.nanmean(e)
        for name, rate, mean, med, failed in rows:
            print(
                f"| {'5 % outliers' if outliers else 'clean'} | {name} | {rate:,.0f} | {mean:.3f} | {med:.3f} "
                f"| {mean / oracle:.2f} | {failed} |"
            )
        rate = {name: r for name, r, *_ in rows}
        peer = rate.get("aniposelib CameraGroup.triangulate")
        if peer:
            ratios.append(
                (
                    outliers,
                    rate["mvbench robust (published, default)"] / peer,
                    rate["mvbench robust refine=True (adaptive σ_px)"] / peer,
                    rate["mvbench dlt"] / peer,
                )
            )
    for outliers, robust, refined, dlt in ratios:
        print(
            f"\nsame run, {'5 % outliers' if outliers else 'clean'}: robust {robust:.1f}× aniposelib, "
            f"robust + refine {refined:.1f}×, dlt {dlt:.1f}× aniposelib",
            end="",
        )
    print(f"\nload average (uptime) after the run: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}")


if __name__ == "__main__":
    main()
