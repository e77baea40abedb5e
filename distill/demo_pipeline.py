"""The whole study end to end on a synthetic cohort it writes itself (what ``mvbench demo`` runs).

synthetic cohort → calibration from board videos → robust reference → distillation → evaluation →
report. Every step records a key (a hash of what it depends on) in ``OUT/steps.json``
(:class:`StepCache`); a rerun with the same settings reuses finished steps. This module only wires
the packages together; the numbers come from ``mvbench.synth``, ``calib``, ``mvbench.evaluate``,
``distill`` and ``reports``. It draws nothing: lines go to ``echo``, bars to a
:class:`mvbench.progress.Progress`.

Example:
    >>> result = run_demo("mvbench-demo", quick=True, echo=print)  # doctest: +SKIP
    >>> result.headline["pck10_body"]["distilled"]  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mvbench import _digest
from mvbench.progress import SILENT, Progress

BOARD = "charuco:7x5:109:87.2:DICT_6X6_250"
# the full demo's board videos (mvbench.video): H.264, a third of mp4v's bytes at the same calibration,
# the board swept over 1400 × 900 mm so every camera sees it far into its image corners (over the
# central 700 × 450 mm the corner distortion was left unconstrained and moved with the codec:
# BENCHMARKS.md, "the demo cohort on disk")
BOARD_VIDEO = dict(codec="h264", crf=22, preset="faster")
BOARD_EXTENT_MM = (1400.0, 900.0)
# the share of held-out recordings with a caregiver in view (several people per camera): the
# reference and every score follow the infant only through the association (mvbench.people)
CAREGIVER = 0.6  # seed 0: 2 of the quick demo's 6 held-out recordings, 12 of the full demo's 20
#: the descriptions of the demo's own progress tasks (training and evaluation report their own)
OWN_TASKS = ("cohort", "board videos", "calibrate")
#: the kernel families the reference step compiles on a machine's first run (mvbench._numba_cache)
KERNELS = ("triangulation", "scores")


def _quiet(line: str) -> None:
    pass


@dataclasses.dataclass(frozen=True)
class DemoPlan:
    """Sizes of one demo run (``quick`` for tests, full for the README). ``board_video``: the board
    videos' encoder settings (fields of :class:`calib.synthetic.VideoEncoding`; empty: mp4v at
    OpenCV's defaults, ~12 Mbit/s and a key frame every 12 at 1920 × 1080); ``board_extent_mm``: the
    region the board is swept over (None: :func:`calib.synthetic.board_trajectory`'s default)."""

    heldout: int
    train: int
    recordings: int
    frames: int
    cameras: int
    image_size: tuple[int, int]
    board_frames: int
    steps: int
    seed: int
    board_video: tuple[tuple[str, object], ...] = ()
    board_extent_mm: tuple[float, float] | None = None

    @classmethod
    def make(cls, quick: bool, seed: int) -> "DemoPlan":
        if quick:
            return cls(
                heldout=6,
                train=6,
                recordings=1,
                frames=200,
                cameras=8,
                image_size=(960, 540),
                board_frames=24,
                steps=150,
                seed=seed,
            )
        return cls(
            heldout=10,
            train=16,
            recordings=2,
            frames=400,
            cameras=8,
            image_size=(1920, 1080),
            board_frames=40,
            steps=300,
            seed=seed,
            board_video=tuple(BOARD_VIDEO.items()),
            board_extent_mm=BOARD_EXTENT_MM,
        )


@dataclasses.dataclass(frozen=True)
class DemoResult:
    """What a demo run left: ``steps`` (each step's ``key``, ``seconds`` when run and ``result``, as in
    ``steps.json``), ``report`` (the report's ``index.md``), ``headline`` (base against distilled per
    metric: medians over infants and the Wilcoxon ``p``), ``seconds`` (this run)."""

    out: Path
    steps: dict[str, dict]
    report: Path
    headline: dict
    seconds: float


def step_key(*parts) -> str:
    """A step's cache key: a digest of ``parts`` (JSON, keys sorted; anything else by ``str``)."""
    return _digest.key(json.dumps(parts, sort_keys=True, default=str))[:16]


class StepCache:
    """Per-step cache keys and timings in ``path`` (``steps.json``, written atomically).

    A step is run unless ``path`` holds it under the same key; its result (JSON-serialisable) is
    stored with the key and the seconds it took. ``heading`` receives ``"N. title"`` before a step
    runs, ``echo`` its closing line, or the one line of a step reused.
    """

    def __init__(
        self,
        path: Path,
        echo: Callable[[str], None] = _quiet,
        heading: Callable[[str], None] | None = None,
        force: bool = False,
    ) -> None:
        self.path = Path(path)
        self.echo, self.heading = echo, heading or echo
        self.done = {} if force or not self.path.exists() else json.loads(self.path.read_text())

    def fresh(self, name: str, key: str) -> bool:
        return self.done.get(name, {}).get("key") == key

    def run(self, number: int, title: str, name: str, key: str, fn: Callable[[], Any]) -> Any:
        from mvbench import _atomic

        if self.fresh(name, key):
            self.echo(f"{number}. {title} — cached ({self.done[name]['seconds']:.1f} s when run)")
            return self.done[name].get("result")
        self.heading(f"{number}. {title}")
        t0 = time.perf_counter()
        result = fn()
        dt = time.perf_counter() - t0
        self.done[name] = {"key": key, "seconds": dt, "result": result}
        _atomic.write_text(self.path, json.dumps(self.done, indent=2, default=str))
        self.echo(f"   done in {dt:.1f} s")
        return result


def run_demo(
    out: str | Path = "mvbench-demo",
    seed: int = 0,
    quick: bool = False,
    force: bool = False,
    *,
    progress: Progress = SILENT,
    echo: Callable[[str], None] = _quiet,
    heading: Callable[[str], None] | None = None,
    on_compile: Callable[[Sequence[str]], object] | None = None,
) -> DemoResult:
    """The whole study on a synthetic cohort in ``out``: calibrate, triangulate, distil, evaluate, report.

    Args:
        out: the output folder (created; a second run reuses its finished steps).
        seed: the random seed: the same seed gives the same numbers.
        quick: a smaller cohort and a shorter run (what the tests run).
        force: recompute every step.
        progress: receives the cohort, board-video and calibration loops (:data:`OWN_TASKS`), the
            training run and the evaluation.
        echo: receives each line of the log (a step's summary, the headline).
        heading: receives each step's heading and ``"headline"`` (default: ``echo``).
        on_compile: called with :data:`KERNELS` before the first step that calls numba's kernels
            when that step is not reused (e.g. to say that the compiler may take a while).

    Returns:
        :class:`DemoResult`.
    """
    from mvbench.evaluate.reference import ReferenceParams

    out = Path(out)
    plan = DemoPlan.make(quick, seed)
    out.mkdir(parents=True, exist_ok=True)
    steps = StepCache(out / "steps.json", echo, heading, force=force)
    cohort, run_dir, eval_dir, report_dir = (
        out / "cohort",
        out / "runs" / "distilled",
        out / "eval",
        out / "report",
    )
    t0 = time.perf_counter()
    k1 = step_key("synth", dataclasses.asdict(plan), CAREGIVER)
    steps.run(
        1,
        "synthetic cohort (with ground truth and board videos)",
        "synth",
        k1,
        lambda: _synth(plan, cohort, progress, echo),
    )
    k2 = step_key(k1, "calibrate", BOARD)
    steps.run(
        2,
        "calibrate each held-out session from its board videos",
        "calibrate",
        k2,
        lambda: _calibrate(cohort, progress, echo),
    )
    k3 = step_key(k2, "reference", ReferenceParams().method)  # a changed method is a new step
    if on_compile is not None and not steps.fresh(
        "reference", k3
    ):  # the first step that calls numba's kernels
        on_compile(KERNELS)
    steps.run(
        3,
        "robust reference triangulation (sapiens, calibrated rig)",
        "reference",
        k3,
        lambda: _reference(cohort, eval_dir / "cache", echo),
    )
    k4 = step_key(k1, "distill", plan.steps, _distill_settings(plan))  # a changed objective is a new run
    steps.run(
        4,
        "distil the teacher into the base head (training infants)",
        "distill",
        k4,
        lambda: _distill(plan, cohort, run_dir, progress, echo),
    )
    k5 = step_key(k3, k4, "evaluate")
    steps.run(
        5,
        "evaluate sapiens, base and distilled on the held-out infants",
        "evaluate",
        k5,
        lambda: _evaluate(cohort, run_dir, eval_dir, progress),
    )
    k6 = step_key(k5, "report")
    rep = steps.run(
        6,
        "report: tables, slope plots, loss composition",
        "report",
        k6,
        lambda: _report(eval_dir, run_dir, report_dir),
    )
    result = DemoResult(out, steps.done, Path(rep["index"]), rep["headline"], time.perf_counter() - t0)
    (heading or echo)("headline")
    for line in headline_lines(result):
        echo(line)
    return result


def headline_lines(result: DemoResult) -> list[str]:
    """The demo's summary: the worst camera's calibration and the reference against the truth
    (when those steps are in ``result.steps``), base against distilled, where the report is."""
    cal = result.steps.get("calibrate", {}).get("result", {}).get("worst", {})
    ref = result.steps.get("reference", {}).get("result", {})
    p, m = result.headline["pck10_body"], result.headline["pa_mpjpe_core11_mm"]
    lines = []
    if cal:
        lines.append(
            f"calibration (worst camera vs truth): focal {cal['focal_pct']:.3f} %, rotation "
            f"{cal['rotation_deg']:.3f}°, centre {cal['centre_mm']:.2f} mm, RMS {cal['rms_px']:.2f} px"
        )
    if ref:
        lines.append(f"reference vs ground truth: median {ref['median_mm']:.1f} mm (core13)")
    lines.append(
        f"PCK@10 body (median over infants): base {p['base']:.3f} → distilled {p['distilled']:.3f} "
        f"(Wilcoxon p = {p['p']:.3g})"
    )
    lines.append(
        f"PA-MPJPE core11 (median over infants): base {m['base']:.1f} mm → distilled "
        f"{m['distilled']:.1f} mm (Wilcoxon p = {m['p']:.3g})"
    )
    lines.append(f"report: {result.report}   ({result.seconds:.0f} s this run)")
    return lines


def _synth(plan: DemoPlan, cohort: Path, progress: Progress, echo) -> dict:
    from calib.synthetic import BoardRendering, VideoEncoding, render_board_videos
    from mvbench.synth import SynthConfig, count_recordings, plan_sessions, session_rig, write_cohort

    cfg = SynthConfig(
        subjects=plan.heldout,
        train_subjects=plan.train,
        recordings_per_session=plan.recordings,
        frames=plan.frames,
        cameras=plan.cameras,
        image_size=plan.image_size,
        seed=plan.seed,
        caregiver=CAREGIVER,
    )
    heldout = [p for p in plan_sessions(cfg) if p.role == "heldout"]
    with progress.task("cohort", total=count_recordings(cfg)) as task:
        write_cohort(cohort, cfg, overwrite=True, on_recording=lambda _r: task.advance())
    extent = {} if plan.board_extent_mm is None else {"extent_mm": plan.board_extent_mm}
    rendering = BoardRendering(n_frames=plan.board_frames, trajectory=extent)
    encoding = VideoEncoding(**dict(plan.board_video))
    with progress.task("board videos", total=len(heldout)) as task:
        for i, p in enumerate(heldout):
            render_board_videos(
                session_rig(cfg, p),
                BOARD,
                cohort / p.subject / p.session / "calibration",
                rendering,
                encoding,
                seed=plan.seed * 1000 + i,
            )
            task.advance()
    echo(
        f"   {plan.heldout} held-out infants × {plan.recordings} recording(s) on {plan.cameras} cameras, "
        f"{plan.train} training infants (one camera each), {plan.frames} frames per recording"
    )
    return {"heldout": [f"{p.subject}/{p.session}" for p in heldout]}


def _calibrate(cohort: Path, progress: Progress, echo) -> dict:
    from calib import calibrate
    from calib.compare import compare_rigs
    from mvbench import read_rig, write_rig
    from mvbench.cohort import load_cohort
    from mvbench.evaluate.accuracy import worst_camera, worst_of

    sessions = [s for s in load_cohort(cohort).sessions if s.role == "heldout"]
    rows = []
    with progress.task("calibrate", total=len(sessions)) as task:
        for s in sessions:
            videos = {cam: str(s.path / "calibration" / f"{cam}.mp4") for cam in s.cameras}
            rig, _report = calibrate(BOARD, videos)
            truth = read_rig(s.path / "calibration_true.toml")
            err = compare_rigs(rig, truth)
            write_rig(rig, s.calibration_path)
            rows.append(dict(session=f"{s.subject}/{s.name}", **worst_camera(err, rig.metadata["error"])))
            task.advance()
    worst = worst_of(rows, ("rms_px", "focal_pct", "rotation_deg", "centre_mm"))
    echo(
        f"   {len(rows)} sessions; worst camera: RMS {worst['rms_px']:.2f} px, focal {worst['focal_pct']:.3f} %, "
        f"rotation {worst['rotation_deg']:.3f}°, centre {worst['centre_mm']:.2f} mm (vs the true rig)"
    )
    return {"sessions": rows, "worst": worst}


def _reference(cohort: Path, cache: Path, echo) -> dict:
    """Triangulate the `sapiens` reference with the calibrated rigs (into evaluate's cache) and
    score it against the ground truth (:func:`mvbench.evaluate.accuracy.reference_errors_mm`)."""
    import numpy as np

    from mvbench import read_rig
    from mvbench.cohort import load_cohort
    from mvbench.evaluate.accuracy import error_summary_mm, reference_errors_mm
    from mvbench.evaluate.reference import ReferenceParams, load_or_build_reference
    from mvbench.layouts import joint_set
    from mvbench.synth import load_ground_truth

    core13 = joint_set("core13", "goliath308")
    errs = []
    for s in (s for s in load_cohort(cohort).sessions if s.role == "heldout"):
        rig, truth = s.rig(), read_rig(s.path / "calibration_true.toml").subset(s.cameras)
        centres, true_centres = np.stack([c.center for c in rig]), np.stack([c.center for c in truth])
        for rec in s.recordings:
            ref = load_or_build_reference(rec, rig, ReferenceParams(), cache)
            gt = load_ground_truth(rec.ground_truth_path)
            errs.append(
                reference_errors_mm(
                    ref.frame_index,
                    ref.points,
                    gt["frame_index"],
                    gt["keypoints_3d"],
                    centres,
                    true_centres,
                    core13,
                )
            )
    out = {**error_summary_mm(np.concatenate(errs)), "method": ReferenceParams().method}
    echo(
        f"   reference vs ground truth (core13): median {out['median_mm']:.1f} mm, mean {out['mean_mm']:.1f} mm, "
        f"95th percentile {out['p95_mm']:.1f} mm ({out['method']})"
    )
    return out


def _distill(plan: DemoPlan, cohort: Path, run_dir: Path, progress: Progress, echo) -> dict:
    from distill.config import dump_config
    from distill.demo import demo_config
    from distill.train import RunPolicy, train
    from mvbench import _atomic

    cfg = demo_config(cohort, optim={"steps": plan.steps}, train={"seed": plan.seed})
    run_dir.mkdir(parents=True, exist_ok=True)
    _atomic.write_text(run_dir / "demo_config.toml", dump_config(cfg))
    # the demo's own folder: a rerun redoes the step
    result = train(cfg, run_dir, progress=progress, policy=RunPolicy(force=True))
    echo(f"   {result.step} steps; final validation loss {result.val_terms.get('total', float('nan')):.4g}")
    return {"run": str(run_dir), "steps": result.step}


def _distill_settings(plan: DemoPlan) -> str:
    """The demo's trainer config as text, without the cohort path (part of the distil step's key)."""
    from distill.config import dump_config
    from distill.demo import demo_config

    return dump_config(demo_config("", optim={"steps": plan.steps}, train={"seed": plan.seed}))


def _evaluate(cohort: Path, run_dir: Path, out: Path, progress: Progress) -> dict:
    from mvbench.evaluate import run_evaluation

    base = f"base=module:distill.model_source:base_source:config='{run_dir / 'demo_config.toml'}'"
    models = ["sapiens=keypoints:sapiens", base, f"distilled={run_dir}"]
    ev = run_evaluation(cohort, models, out, progress=progress)
    return {"models": ev.models, "problems": len(ev.problems)}


def _report(eval_dir: Path, run_dir: Path, out: Path) -> dict:
    import pandas as pd

    from reports import write_report
    from reports.stats import headline

    index = write_report([eval_dir], "base", out, train_log=run_dir / "log.csv")
    head = headline(
        pd.read_csv(eval_dir / "per_infant.csv"), "base", "distilled", ["pck10_body", "pa_mpjpe_core11_mm"]
    )
    return {"index": str(index), "headline": head}
