"""Time ``mvbench evaluate`` on study-shaped synthetic recordings, today's code beside this one.

The study cohort: 173 recordings × 8 cameras × 1800 frames (180 scored at stride 10) × 308
keypoints ≈ 77 M reference detections. This writes ``--recordings`` recordings of that shape as
plain ``np.savez`` files (the way users write them: nothing converted ahead, every frame stored),
then for each cohort size in ``--sizes`` (the first n recordings, as symlinked subject folders)
runs three passes, each in a fresh process (as a researcher's reruns are: only the cache folder
carries over):

1. cold: the reference triangulated and two models scored (``sapiens`` as a model, ``sam3d-sim``);
2. new model: the cached reference reused, one more model scored;
3. resume: everything cached.

Each size is run with this checkout and, with ``--baseline [NAME=]DIR`` (repeatable: a checkout of other
code, e.g. ``git worktree add --detach /tmp/base main``), with that code, interleaved round by round so a slow spell
of a shared machine hits both. The per-recording cost is the least-squares slope over the sizes
(the fixed cost, its intercept, is shown apart, and so is process start-up: imports and loading
the compiled triangulation kernels); the projection for the study is intercept + 173 × slope.

    python benchmarks/evaluate.py --recordings 20 --sizes 5,10,20 --baseline main=/tmp/base [--workers 2]
    python benchmarks/evaluate.py --io          # the file formats side by side (one sapiens file)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

FULL_RECORDINGS, FULL_CAMERAS, FULL_FRAMES, KEYPOINTS = 173, 8, 1800, 308
PASSES = [
    ("cold", "cold: reference + 2 models", ["keypoints:sapiens", "keypoints:sam3d-sim"]),
    (
        "new_model",
        "new model, cached reference",
        ["keypoints:sapiens", "keypoints:sam3d-sim", "again=keypoints:sam3d-sim"],
    ),
    (
        "resume",
        "resume, all cached",
        ["keypoints:sapiens", "keypoints:sam3d-sim", "again=keypoints:sam3d-sim"],
    ),
]


def _cpu() -> float:
    """CPU seconds of this process, all threads (user + system): on a machine shared with other
    jobs this moves far less than wall time, and bounds the wall time an idle machine would take."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


# ---- child: one process, one code version, one cohort ------------------------------------------
def child(cohort: Path, out: Path, workers: int | None, pass_key: str) -> None:
    t0 = time.perf_counter()
    import numpy as np

    from mvbench.camera import Rig  # noqa: F401 - part of the start-up every run pays
    from mvbench.evaluate import run_evaluation
    from mvbench.synth import nominal_rig
    from mvbench.triangulation import triangulate

    rig = nominal_rig(np.random.default_rng(0), 2, (640, 480))
    triangulate(rig, np.full((2, 1, 3), np.nan))  # loads the compiled kernels (cached on disk)
    res = {"startup_s": time.perf_counter() - t0, "load_before": _load()}
    models = next(m for key, _, m in PASSES if key == pass_key)
    try:
        from mvbench.evaluate import EvalOptions

        settings = {"options": EvalOptions(workers=workers)}
    except ImportError:  # a --baseline checkout from before EvalOptions
        settings = {"workers": workers}
    t, c = time.perf_counter(), _cpu()
    ev = run_evaluation(cohort, models, out, progress=False, warn=lambda s: None, **settings)
    res[pass_key] = time.perf_counter() - t
    res[f"{pass_key}_cpu"] = _cpu() - c
    res[f"{pass_key}_refs_built"] = ev.n_references_built
    if getattr(ev, "timings", None):
        res[f"{pass_key}_timings"] = ev.timings
    res["load_after"] = _load()
    print("RESULT " + json.dumps(res), flush=True)


def _run_child(code: Path | None, cohort: Path, out: Path, workers: int | None) -> dict:
    """The three passes, each in a fresh process as a researcher's reruns are (nothing carried over
    in memory: only what the cache folder holds)."""
    env = dict(os.environ)
    if code is not None:
        env["PYTHONPATH"] = str(code) + os.pathsep + env.get("PYTHONPATH", "")
    res: dict = {}
    for key, _, _ in PASSES:
        cmd = [sys.executable, __file__, "--child", str(cohort), "--out", str(out), "--pass", key]
        if workers:
            cmd += ["--workers", str(workers)]
        p = subprocess.run(
            cmd, env=env, capture_output=True, text=True, cwd=str(code or Path(__file__).parents[1])
        )
        line = next((ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")), None)
        if line is None:
            raise RuntimeError(f"benchmark child failed ({code or 'this checkout'}):\n{p.stdout}\n{p.stderr}")
        one = json.loads(line[len("RESULT ") :])
        res.setdefault("load_before", one["load_before"])
        res["startup_s"] = max(res.get("startup_s", 0.0), one.pop("startup_s"))
        one.pop("load_before")
        res.update(one)
    return res


def _baseline(arg: str) -> tuple[str, Path]:
    name, _, path = arg.rpartition("=")
    return (name or "today"), Path(path).resolve()


def _view(cohort: Path, subjects: list[str], where: Path) -> Path:
    """A cohort of the first subjects: symlinked subject folders."""
    where.mkdir(parents=True, exist_ok=True)
    for s in subjects:
        (where / s).symlink_to(cohort / s, target_is_directory=True)
    return where


def _fit(ns, ts) -> tuple[float, float]:
    import numpy as np

    slope, intercept = np.polyfit(np.asarray(ns, float), np.asarray(ts, float), 1)
    return float(slope), float(intercept)


def _same_tables(a: Path, b: Path) -> str:
    names = ["per_recording.csv", "per_infant.csv", "summary.csv", "coverage.csv", "problems.csv"]
    diff = [n for n in names if (a / n).read_bytes() != (b / n).read_bytes()]
    return "byte-identical" if not diff else "differ: " + ", ".join(diff)


def cohort_timings(args) -> None:
    from mvbench.synth import SynthConfig, write_cohort

    work = Path(tempfile.mkdtemp(prefix="mvbench-bench-"))
    cohort = args.keep or work / "cohort"
    sizes = sorted({int(s) for s in args.sizes.split(",")} | {args.recordings})
    try:
        t0 = time.perf_counter()
        if not (cohort / "cohort.toml").exists():
            write_cohort(
                cohort,
                SynthConfig(
                    subjects=args.recordings,
                    train_subjects=0,
                    sessions_per_subject=1,
                    recordings_per_session=1,
                    frames=args.frames,
                    cameras=args.cameras,
                    keypoint_form="plain",
                ),
                overwrite=True,
            )
        subjects = sorted(p.name for p in cohort.iterdir() if p.is_dir())
        sampled = len(range(0, args.frames, 10))
        print(
            f"cohort: up to {args.recordings} recordings × {args.cameras} cameras × {args.frames} frames "
            f"({sampled} scored) × {KEYPOINTS} keypoints, plain np.savez ({time.perf_counter() - t0:.0f} s to write "
            f"or reuse); sizes {sizes}; {args.rounds} interleaved rounds; "
            f"mode: {'Dask LocalCluster, %d workers' % args.workers if args.workers else 'in-process'}; "
            f"CPUs: {os.cpu_count()}; load at start: {_load()}"
        )
        codes = [("this", None)] + [_baseline(b) for b in args.baseline]
        runs: dict = {}
        for r in range(args.rounds):
            for n in sizes:
                view = _view(cohort.resolve(), subjects[:n], work / f"r{r}_n{n}_view")
                for name, code in codes if r % 2 == 0 else codes[::-1]:
                    out = work / f"r{r}_n{n}_{name}"
                    res = _run_child(code, view, out, args.workers)
                    res["out"] = str(out)
                    runs.setdefault((name, n), []).append(res)
                    print(
                        f"  round {r + 1} n={n:3d} {name:5s}: "
                        + ", ".join(f"{k} {res[k]:.2f} s" for k, *_ in PASSES)
                        + f" (start-up {res['startup_s']:.1f} s; load {res['load_before']} → {res['load_after']})",
                        flush=True,
                    )
        _report(runs, codes, sizes, args)
        n = max(sizes)
        for name, _ in codes[1:]:
            print(
                f"\nresult tables at n={n}, cold pass, this vs {name}: "
                f"{_same_tables(Path(runs[('this', n)][0]['out']), Path(runs[(name, n)][0]['out']))}"
            )
        print(f"load at end: {_load()}")
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
        else:
            for p in work.glob("r*_view"):
                shutil.rmtree(p, ignore_errors=True)


def _report(runs, codes, sizes, args) -> None:
    import numpy as np

    measures = [("wall", "")] + ([] if args.workers else [("CPU (all threads)", "_cpu")])
    for title, suffix in measures:
        print(f"\n{title} seconds, median of the rounds:\n")
        print(
            "| code | pass | "
            + " | ".join(f"s / rec at n={n}" for n in sizes)
            + " | slope s / rec | intercept s | projected 173 recordings |"
        )
        print("| --- | --- | " + " | ".join("---" for _ in sizes) + " | --- | --- | --- |")
        proj = {}
        for name, _ in codes:
            for key, label, _ in PASSES:
                med = [float(np.median([r[key + suffix] for r in runs[(name, n)]])) for n in sizes]
                slope, icept = _fit(sizes, med)
                proj[(name, key)] = icept + FULL_RECORDINGS * slope
                cells = " | ".join(f"{t / n:.3f}" for t, n in zip(med, sizes))
                print(
                    f"| {name} | {label} | {cells} | {slope:.3f} | {icept:.2f} | {proj[(name, key)]:.1f} s |"
                )
        for name, _ in codes[1:]:
            print(
                f"\nsame-run ratio {name} / this (projected 173): "
                + ", ".join(
                    f"{key} {proj[(name, key)] / proj[('this', key)]:.1f}×" for key, _, _ in PASSES[:2]
                )
            )
    starts = {
        name: float(np.median([r["startup_s"] for n in sizes for r in runs[(name, n)]])) for name, _ in codes
    }
    print(
        "\nprocess start-up (imports + compiled kernels loaded), median wall: "
        + ", ".join(f"{k} {v:.1f} s" for k, v in starts.items())
    )
    if args.workers:
        cs = [r.get("cold_timings", {}).get("cluster_start_s") for n in sizes for r in runs[("this", n)]]
        cs = [c for c in cs if c is not None]
        if cs:
            print(
                f"Dask cluster start ({args.workers} workers), median over the runs: {np.median(cs):.1f} s per pass"
            )


# ---- the file formats side by side --------------------------------------------------------------
def io_timings(args) -> None:
    """One study-shaped sapiens file (1800 frames × 308 keypoints): write, read all, read the 180
    scored frames, in the formats considered (best of 7, same process)."""
    import numpy as np

    from mvbench import KeypointSet, read_keypoints, write_keypoints
    from mvbench.keypoints import validate
    from mvbench.synth import SynthConfig, write_cohort

    work = Path(tempfile.mkdtemp(prefix="mvbench-io-"))
    try:
        c = write_cohort(
            work / "c",
            SynthConfig(
                subjects=1,
                train_subjects=0,
                recordings_per_session=1,
                frames=args.frames,
                cameras=1,
                keypoint_form="plain",
            ),
        )
        src = c.recordings[0].keypoint_path(args.io_source, "cam01")
        kp = read_keypoints(src)
        frames = kp.frame_index[kp.frame_index % 10 == 0]

        def best(fn, n=args.repeat):
            ts = []
            for _ in range(n):
                t = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t)
            return 1e3 * min(ts)

        def today_read(p):  # the reader before this change: np.load of every member, all frames validated
            with np.load(p, allow_pickle=False) as z:
                whole = KeypointSet(
                    np.asarray(z["keypoints"], np.float32),
                    z["frame_index"].astype(np.int64),
                    str(z["layout"]),
                    bbox=np.asarray(z["bbox"], np.float32),
                    keypoints_3d=np.asarray(z["keypoints_3d"], np.float32) if "keypoints_3d" in z else None,
                )
            validate(whole, p)
            return whole.select_frames(np.isin(whole.frame_index, frames))

        rows = [
            (
                "plain np.savez, np.load whole file (today's reader)",
                "plain",
                lambda p: today_read(p),
                lambda p: today_read(p),
            )
        ]
        rows.append(
            (
                "plain np.savez, memory-mapped members (this reader)",
                "plain",
                lambda p: read_keypoints(p),
                lambda p: read_keypoints(p, frames=frames),
            )
        )
        rows.append(
            (
                "np.savez_compressed (this reader: decodes whole)",
                "compressed",
                lambda p: read_keypoints(p),
                lambda p: read_keypoints(p, frames=frames),
            )
        )
        rows.append(
            (
                "packed v2 (write_keypoints packed=2: uint16 codes, rows memory-mapped)",
                "packed2",
                lambda p: read_keypoints(p),
                lambda p: read_keypoints(p, frames=frames),
            )
        )
        rows.append(
            (
                "packed v3 (packed=True: the codes entropy-coded in chunks of 50 frames)",
                "packed",
                lambda p: read_keypoints(p),
                lambda p: read_keypoints(p, frames=frames),
            )
        )
        writers = {
            "plain": lambda p: write_keypoints(p, kp, compressed=False),
            "compressed": lambda p: write_keypoints(p, kp, compressed=True),
            "packed2": lambda p: write_keypoints(p, kp, packed=2),
            "packed": lambda p: write_keypoints(p, kp, packed=True),
        }
        print(
            f"one {args.io_source} file: {len(kp)} frames × {kp.keypoints.shape[1]} keypoints, {len(frames)} scored; "
            f"load {_load()}; best of {args.repeat}, the forms interleaved"
        )
        ref_kp = kp.select_frames(np.isin(kp.frame_index, frames))
        ref = ref_kp.keypoints
        ops = {}
        for label, form, read_all, read_some in rows:
            p = work / f"{form}.npz"
            ops[label] = [
                (lambda p=p, form=form: writers[form](p)),
                (lambda p=p, f=read_all: f(p)),
                (lambda p=p, f=read_some: f(p)),
            ]
        best_ms = {label: [np.inf] * 3 for label in ops}
        for _ in range(args.repeat):  # round-robin: a slow spell hits every form alike
            for label, fns in ops.items():
                for i, fn in enumerate(fns):
                    t = time.perf_counter()
                    fn()
                    best_ms[label][i] = min(best_ms[label][i], 1e3 * (time.perf_counter() - t))
        print(
            "| form | MB | write ms | read all ms | read scored frames ms | max |Δxy| px | max |Δconf| | max |Δ3D| mm |"
        )
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        for label, form, _, read_some in rows:
            p = work / f"{form}.npz"
            got_kp = read_some(p)
            got = got_kp.keypoints
            err = float(np.nanmax(np.abs(got[..., :2] - ref[..., :2])))
            err_c = float(np.max(np.abs(got[..., 2].astype(np.float64) - ref[..., 2])))
            err_3d = (
                float(np.nanmax(np.abs(got_kp.keypoints_3d - ref_kp.keypoints_3d)))
                if ref_kp.keypoints_3d is not None
                else float("nan")
            )
            w, r_all, r_some = best_ms[label]
            print(
                f"| {label} | {p.stat().st_size / 1e6:.2f} | {w:.1f} | {r_all:.1f} | {r_some:.2f} | {err:.4f} | "
                f"{err_c:.1e} | {err_3d:.4f} |"
            )
        try:
            import zarr
        except ImportError:
            print("(zarr not installed: chunked-store row skipped)")
            return
        zp = work / "k.zarr"

        def zwrite():
            shutil.rmtree(zp, ignore_errors=True)
            g = zarr.open_group(str(zp), mode="w")
            g.create_array("keypoints", data=kp.keypoints, chunks=(10, kp.keypoints.shape[1], 3))
            g.create_array("frame_index", data=kp.frame_index)

        def zread(select):
            g = zarr.open_group(str(zp), mode="r")
            fi = g["frame_index"][:]
            r = np.flatnonzero(np.isin(fi, frames)) if select else slice(None)
            return g["keypoints"].get_orthogonal_selection((r, slice(None), slice(None)))

        tw = best(zwrite, 3)
        size = sum(f.stat().st_size for f in zp.rglob("*") if f.is_file())
        print(
            f"| zarr {zarr.__version__}, chunks of 10 frames, default codec | {size / 1e6:.2f} | {tw:.1f} | "
            f"{best(lambda: zread(False)):.1f} | {best(lambda: zread(True)):.2f} | 0.0000 |"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=20, help="recordings written (the largest size)")
    ap.add_argument("--sizes", default="5,10,20", help="cohort sizes timed (comma-separated)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (the median is reported)")
    ap.add_argument("--cameras", type=int, default=FULL_CAMERAS)
    ap.add_argument(
        "--frames", type=int, default=FULL_FRAMES, help="frames per recording (every 10th scored)"
    )
    ap.add_argument(
        "--workers", type=int, default=None, help="Dask local cluster workers (default in-process)"
    )
    ap.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="[NAME=]DIR",
        help="a checkout of other code (e.g. main), run interleaved; may be repeated",
    )
    ap.add_argument(
        "--keep", type=Path, default=None, help="write the cohort here and keep it (reused when present)"
    )
    ap.add_argument("--io", action="store_true", help="only the file formats side by side")
    ap.add_argument(
        "--io-source",
        default="sapiens",
        choices=("sapiens", "sam3d-sim"),
        help="--io: which synthetic source's file (sam3d-sim carries 70 keypoints with 3D)",
    )
    ap.add_argument("--repeat", type=int, default=15, help="--io: repetitions (best is reported)")
    ap.add_argument("--child", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--pass", dest="pass_key", default="cold", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        child(args.child, args.out, args.workers, args.pass_key)
    elif args.io:
        io_timings(args)
    else:
        cohort_timings(args)


if __name__ == "__main__":
    main()
