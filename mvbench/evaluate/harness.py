"""The evaluation loop over a cohort: choose recordings, run :func:`~mvbench.evaluate.unit.evaluate_recording`
on each (in-process, on a local Dask cluster with ``workers``, or on an existing one with
``scheduler``: :class:`EvalOptions`), collect tables and write them.

Recordings are the unit of work. Sessions with fewer than ``min_cameras`` cameras are skipped and
listed in ``problems.csv``; a warning counts those that are not training sessions (``role = "train"``
in session.toml: single-camera by design, so skipping them is no news). Same-view PCK is scored on each subject's
earliest scored recording only.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

from mvbench._lock import writer_lock
from mvbench._text import count as _count
from mvbench.cohort import load_cohort
from mvbench.errors import InputError
from mvbench.evaluate.reference import ReferenceParams
from mvbench.evaluate.unit import EvalConfig, RecordingOutcome, evaluate_recording
from mvbench.sources.base import ModelSpec, parse_model_arg, resolve
from mvbench.models.config import absolute_model_spec
from mvbench.progress import SILENT, Progress, as_progress
from mvbench.validation import check_source_present, listed_but_missing

if TYPE_CHECKING:
    from mvbench.cohort import Cohort, Recording
    from mvbench.sources.base import ModelSource


@dataclasses.dataclass
class Evaluation:
    """The collected outcome of a run (tables are built by :mod:`mvbench.evaluate.outputs`)."""

    models: list[str]
    outcomes: list[RecordingOutcome]
    problems: list[dict]
    n_references_built: int = 0
    timings: dict = dataclasses.field(default_factory=dict)  # seconds: cluster_start_s (Dask), scoring_s
    reference_method: str = ""
    reference_source: str = ""  # the keypoint source triangulated into the reference
    reference_models: list[str] = dataclasses.field(
        default_factory=list
    )  # labels of keypoints:<reference_source>
    tables_dir: Path | None = None  # where the tables were written (the --out folder, or its partial/)

    @property
    def n_unusable(self) -> int:
        """Problems where an input existed but could not be used (corrupt or invalid file, rejected
        model output, crashed model, unreadable calibration); absent data is not counted."""
        return sum(bool(p.get("unusable")) for p in self.problems)

    @property
    def n_scored(self) -> int:
        """Recordings where at least one model scored at least one metric value."""
        return sum(any(n for r in o.results.values() for _, n in r.sums.values()) for o in self.outcomes)


def select_recordings(
    cohort: Cohort, min_cameras: int = 2
) -> tuple[list[tuple[Recording, bool]], list[dict]]:
    """``([(recording, same_view)], skipped_problems)`` in study order.

    ``same_view`` marks each subject's earliest recording among the scored (multi-camera) ones.
    """
    chosen, skipped = [], []
    for subj in cohort.subjects:
        first = True
        for session in subj.sessions:
            if len(session.cameras) < min_cameras:
                why = " (a training session)" if session.role == "train" else ""
                skipped.append(
                    dict(
                        model="",
                        subject=subj.name,
                        session=session.name,
                        recording="",
                        camera="",
                        problem=f"session has {len(session.cameras)} camera(s){why}; multi-view scoring "
                        f"needs ≥ {min_cameras}: skipped",
                    )
                )
                continue
            for rec in session.recordings:
                chosen.append((rec, first))
                first = False
    return chosen, skipped


def resolve_models(models: list[str | ModelSpec]) -> list[tuple[ModelSpec, ModelSource]]:
    """Resolve every ``--model`` argument (fail fast, before any work); labels must be unique.

    Returns:
        ``[(ModelSpec, source)]``.

    Raises:
        InputError: an unknown spec, or two models with the same label.
    """
    if not models:
        raise InputError(None, "no --model given")
    out, seen = [], set()
    for arg in models:
        spec = parse_model_arg(arg) if isinstance(arg, str) else arg
        if spec.spec.startswith(("module:", "onnx:", "torch:")):  # the same files in a worker elsewhere
            spec = ModelSpec(spec.label, absolute_model_spec(spec.spec))
        source = resolve(spec)
        if source.name in seen:
            raise InputError(
                None, f"two models are labelled {source.name!r}; use --model NAME=SPEC to tell them apart"
            )
        seen.add(source.name)
        out.append((ModelSpec(source.name, spec.spec), source))
    return out


@dataclasses.dataclass(frozen=True)
class EvalOptions:
    """How :func:`run_evaluation` runs (``mvbench evaluate``'s options; the worker's own settings
    are :class:`~mvbench.evaluate.unit.EvalConfig`, built from these).

    Attributes:
        reference: keypoint source of the reference model (``--reference``).
        stride: frame sampling stride: frames with ``frame_index % stride == 0`` are scored.
        protocol_exact: the published robust triangulation (the default now; wins over ``refine``).
        refine: the opt-in pixel refinement of the robust triangulation (adaptive σ_px).
        min_cameras: sessions with fewer cameras are skipped and counted.
        subject: with several people per camera, the subject rule (:func:`mvbench.people.parse_subject`;
            default: each session's ``[people] subject``, else ``default_subject``, else the smallest person).
        default_subject: the rule of sessions without their own (a cohort's ``mvbench.toml`` ``subject``).
        workers: run on a local Dask cluster of this many worker processes (None: in this process).
        scheduler: address of an existing Dask scheduler (wins over ``workers``).
        partial_if_unusable: when some input was unusable, write the tables to ``out_dir/partial/``
            and leave ``out_dir``'s own tables as they are (``mvbench evaluate`` without
            ``--allow-unusable``, which then exits 2); :attr:`Evaluation.tables_dir` says where they went.
            A run that writes ``out_dir``'s tables removes an older ``partial/``.
        wait: when another run holds ``out_dir``'s writer lock (:mod:`mvbench._lock`), wait for it
            instead of raising.
    """

    reference: str = "sapiens"
    stride: int = 10
    protocol_exact: bool = False
    refine: bool = False
    min_cameras: int = 2
    subject: str | None = None
    default_subject: str | None = None
    workers: int | None = None
    scheduler: str | None = None
    partial_if_unusable: bool = False
    wait: bool = False


@dataclasses.dataclass
class _Plan:
    """What :func:`run_evaluation` has checked before scoring: the ``cohort``, the ``resolved``
    models, the ``chosen`` recordings (with their same-view flag), the ``problems`` so far, the
    workers' ``config`` and the output folder ``out_dir``."""

    cohort: Cohort
    resolved: list[tuple[ModelSpec, ModelSource]]
    chosen: list[tuple[Recording, bool]]
    problems: list[dict]
    config: EvalConfig
    out_dir: Path


def run_evaluation(
    cohort_path: str | Path,
    models: list[str],
    out_dir: str | Path,
    options: EvalOptions = EvalOptions(),
    *,
    progress: Progress = SILENT,
    warn: Callable[[str], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> Evaluation:
    """Evaluate ``models`` on a cohort and write the tables to ``out_dir`` (see :func:`write_outputs`).

    Args:
        cohort_path: cohort directory (``docs/formats.md``).
        models: ``--model`` arguments (``[NAME=]SPEC``).
        out_dir: output directory; ``out_dir/cache`` holds the reference and per-result caches.
        options: the reference, sampling, cluster and output settings (:class:`EvalOptions`).
        progress: told of each recording scored (a task ``evaluating`` of one unit per recording;
            :mod:`mvbench.progress`). ``False`` is still accepted as :data:`~mvbench.progress.SILENT`.
        warn: called with each problem line (default: printed on stderr).
        on_start: called once every input has been checked, before the first recording is scored
            (the CLI says there that numba is about to compile).

    Raises:
        InputError: no cohort, an ``out_dir`` that cannot be written (:func:`mvbench._outputs.check_output`)
            or that another run is writing, a ``reference`` source no recording has, unknown model spec, a
            ``keypoints:`` source or ``trc:`` pattern that no scored recording has, nothing to score
            or nothing scored (then no table is written and an existing result stays).
    """
    from mvbench._outputs import check_output

    progress = as_progress(progress)
    out_dir = check_output(out_dir, "--out", "dir", inputs=[cohort_path])
    cohort = load_cohort(cohort_path)
    check_source_present(cohort, options.reference, "--reference")  # a typo would give empty tables
    from mvbench.people import parse_subject
    from mvbench.settings import fill_subject_rule

    subject = options.subject
    if subject is not None:
        subject = str(parse_subject(subject, "--subject"))  # a typo fails before any work
    if options.default_subject is not None:
        fill_subject_rule(
            cohort.sessions, str(parse_subject(options.default_subject, "the cohort's subject rule"))
        )
    resolved = resolve_models(models)
    config = EvalConfig(
        reference=ReferenceParams(
            source=options.reference,
            stride=int(options.stride),
            refine=options.refine and not options.protocol_exact,
            subject=subject,
        ),
        cache_dir=out_dir / "cache",
    )
    min_cameras = options.min_cameras
    chosen, problems = select_recordings(cohort, min_cameras)
    if not chosen:
        raise InputError(cohort.path, f"no session with ≥ {min_cameras} cameras to score")
    check_models_present(cohort, resolved, [rec for rec, _ in chosen])
    warn = warn or _stderr_warn
    roles = {(s.subject, s.name): s.role for s in cohort.sessions}
    unexpected = [p for p in problems if roles.get((p["subject"], p["session"])) != "train"]
    if unexpected:
        warn(
            f"{_count(len(unexpected), 'session')} with fewer than {min_cameras} cameras skipped (listed in "
            f"problems.csv)"
        )
    for path, text, where in listed_but_missing(cohort):  # as validate lists them: never a silent gap
        warn(f"{path}: {text}")
        problems.append(dict(model="", camera="", problem=f"{path}: {text}", unusable=True, **where))
    with writer_lock(out_dir, "mvbench evaluate", wait=options.wait, notify=warn):
        return _evaluate(
            _Plan(cohort, resolved, chosen, problems, config, out_dir), options, progress, warn, on_start
        )


def _evaluate(
    plan: _Plan,
    options: EvalOptions,
    progress: Progress,
    warn: Callable[[str], None],
    on_start: Callable[[], None] | None,
) -> Evaluation:
    """The scoring and the tables of :func:`run_evaluation`, under ``plan.out_dir``'s writer lock."""
    import shutil

    from mvbench.evaluate.outputs import PARTIAL_DIR, write_outputs

    cohort, chosen, problems, config, out_dir = (
        plan.cohort,
        plan.chosen,
        plan.problems,
        plan.config,
        plan.out_dir,
    )
    reference = config.reference.source
    labels = [spec.label for spec, _ in plan.resolved]
    outcomes = []
    specs = [spec for spec, _ in plan.resolved]
    built = {spec.label: src for spec, src in plan.resolved}
    timings: dict = {}
    if on_start is not None:
        on_start()
    t0 = time.perf_counter()
    for outcome in _run(chosen, specs, built, config, options.workers, options.scheduler, progress, timings):
        for p in outcome.problems:
            warn(p["problem"])
        problems.extend(outcome.problems)
        outcomes.append(outcome)
    key = {(r.session.subject, r.session.name, r.name): i for i, (r, _) in enumerate(chosen)}
    outcomes.sort(key=lambda o: key[(o.subject, o.session, o.recording)])
    timings["scoring_s"] = time.perf_counter() - t0 - timings.get("cluster_start_s", 0.0)
    ev = Evaluation(
        labels,
        outcomes,
        problems,
        sum(o.reference_built for o in outcomes),
        timings,
        reference_method=config.reference.method,
        reference_source=reference,
        reference_models=[spec.label for spec in specs if spec.spec == f"keypoints:{reference}"],
    )
    if ev.n_scored == 0:  # never replace an existing result with empty tables
        first = next((p["problem"] for p in problems if p.get("problem")), "no problem recorded")
        raise InputError(
            cohort.path,
            f"nothing scored in {len(outcomes)} recording(s) (first problem: {first}); no table written",
        )
    if ev.n_unusable and options.partial_if_unusable:  # a refused run never replaces a complete table set
        ev.tables_dir = out_dir / PARTIAL_DIR
    else:
        ev.tables_dir = out_dir
        if (out_dir / PARTIAL_DIR).is_dir():  # an earlier refused run's tables: superseded now
            shutil.rmtree(out_dir / PARTIAL_DIR)
    write_outputs(ev.tables_dir, ev)
    return ev


def check_models_present(
    cohort: Cohort, resolved: list[tuple[ModelSpec, ModelSource]], recordings: list[Recording]
) -> None:
    """Every model whose source can tell (``check_present``: ``keypoints:``, ``trc:``) has output
    for at least one of ``recordings``; :class:`InputError` naming the spec and where it looked."""
    for _, source in resolved:
        check = getattr(source, "check_present", None)
        if callable(check):
            check(cohort, recordings)


def _stderr_warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr, flush=True)


def _run(
    chosen: list[tuple[Recording, bool]],
    specs: list[ModelSpec],
    built: dict[str, ModelSource],
    config: EvalConfig,
    workers: int | None,
    scheduler: str | None,
    progress: Progress,
    timings: dict,
) -> Iterator[RecordingOutcome]:
    with progress.task("evaluating", total=len(chosen)) as task:
        if workers is None and scheduler is None:
            for rec, same_view in chosen:
                yield evaluate_recording(rec, specs, config, same_view, built)
                task.advance()
            return
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        t0 = time.perf_counter()
        if scheduler is not None:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(
                n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster)
        timings["cluster_start_s"] = time.perf_counter() - t0
        try:
            futures = [
                client.submit(evaluate_recording, rec, specs, config, sv, pure=False) for rec, sv in chosen
            ]
            for fut in as_completed(futures):
                yield fut.result()
                task.advance()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
