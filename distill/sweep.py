"""The shape/scale-constraint ablation (the paper's Supplementary Table S1) as one function.

``sweep(cfg, out, lambdas=(0.05, 0.005, 0.0), masked=True)`` trains

* ``masked`` — the reported configuration: shape/scale readout rows masked (``λ_ss`` unused);
* ``lambda_<λ>`` for each ``λ`` — readout rows trained under the L2 prior ``λ_ss = λ``, optionally
  with the dense-weight rebalancing the paper's trained-readout runs carry (``rebalance`` =
  multipliers of ``w_normal, w_depth, w_silh``; the paper's are about 26×, 128×, 100×);

each to its configured step count, evaluates every run at its **final** checkpoint (no
loss-minimum selection) together with the base head through :func:`mvbench.evaluate.run_evaluation`
on the config's cohort, and writes, from those results and the runs' own logs:

``OUT/runs/<run>/`` (config, logs, checkpoints), ``OUT/eval/`` (per_infant.csv …),
``OUT/report/`` (:func:`reports.write_report`: main table, paired tests, slope plots,
``ablation.md/.tex/.csv`` and the reported run's ``losses.md``), ``OUT/report/losses_<run>.md/.csv``
(every run's loss composition at its last validation step; the CSV unrounded) and ``OUT/sweep.md`` (both tables together).
A finished run (its final checkpoint present) is reused and an interrupted one resumed from its
newest checkpoint, so an interrupted sweep continues.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

from mvbench.io import write_text
from mvbench.errors import InputError
from mvbench.progress import SILENT, Progress, as_progress

if TYPE_CHECKING:
    from distill.config import Config

#: The paper's trained-readout runs raise normals, depth and silhouette weights by about these factors.
PAPER_REBALANCE = (26.0, 128.0, 100.0)


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """One run of the sweep: its name and the config changes it makes."""

    name: str
    train_shape_scale: bool
    lambda_ss: float
    rebalanced: bool


def plan_runs(
    lambdas: Sequence[float], masked: bool = True, rebalance: Sequence[float] | None = None
) -> list[SweepRun]:
    """The runs, ordered by decreasing constraint (masked first, then λ from strong to none)."""
    runs = [SweepRun("masked", False, 0.0, False)] if masked else []
    for lam in sorted({float(x) for x in lambdas}, reverse=True):
        if lam < 0:
            raise InputError(None, f"--lambda-ss values must be ≥ 0, got {lam}")
        runs.append(SweepRun(f"lambda_{lam:g}", True, lam, rebalance is not None))
    if not runs:
        raise InputError(None, "nothing to sweep: no λ_ss values and --no-masked")
    return runs


def run_config(cfg: Config, run: SweepRun, rebalance: Sequence[float] | None = None) -> Config:
    """The config of one sweep run (the base config with the run's readout mode, λ_ss and weights)."""
    loss = {"lambda_ss": run.lambda_ss}
    if run.rebalanced:
        a, b, c = rebalance
        loss |= {
            "w_normal": cfg.loss.w_normal * a,
            "w_depth": cfg.loss.w_depth * b,
            "w_silh": cfg.loss.w_silh * c,
        }
    return cfg.replace(train={"train_shape_scale": run.train_shape_scale}, loss=loss)


def _finished(run_dir: Path, steps: int) -> bool:
    from distill import checkpoint as ckpt

    p = ckpt.latest_checkpoint(run_dir)
    return p is not None and ckpt.Checkpoint(p).step >= steps


def sweep(
    cfg: Config,
    out: str | os.PathLike,
    lambdas: Sequence[float] = (0.05, 0.005, 0.0),
    *,
    masked: bool = True,
    rebalance: Sequence[float] | None = None,
    steps: int | None = None,
    progress: Progress = SILENT,
    echo: Callable[[str], None] = print,
) -> Path:
    """Train, evaluate and tabulate the sweep (module docstring). Returns ``OUT/sweep.md``.

    ``progress`` (:mod:`mvbench.progress`) is passed to every run's :func:`distill.train.train` and to the
    evaluation; ``echo`` gets the sweep's own log lines.

    Raises:
        InputError: no cohort in the config, bad λ values, a bad rebalance triple.
    """
    from distill.config import dump_config
    from distill.train import RunPolicy, train
    from mvbench.evaluate import run_evaluation
    from reports import write_report
    from reports.losses import loss_composition, loss_table, read_train_log
    from reports.render import to_markdown

    progress = as_progress(progress)
    if not cfg.data.cohort:
        raise InputError(None, "[data] cohort is not set")
    if rebalance is not None and (len(rebalance) != 3 or any(x <= 0 for x in rebalance)):
        raise InputError(
            None, f"rebalance needs three positive factors (normals, depth, silhouette), got {rebalance}"
        )
    cfg = cfg.absolute()
    out = Path(out)
    runs = plan_runs(lambdas, masked, rebalance)
    n_steps = int(steps if steps is not None else cfg.optim.steps)
    out.mkdir(parents=True, exist_ok=True)
    base_cfg = out / "base_config.toml"
    write_text(base_cfg, dump_config(cfg))
    run_dirs = {}
    for run in runs:
        rdir = out / "runs" / run.name
        run_dirs[run.name] = rdir
        if _finished(rdir, n_steps):
            echo(f"sweep: {run.name} — finished earlier, reused")
            continue
        rcfg = run_config(cfg, run, rebalance)
        echo(
            f"sweep: {run.name} (readout {'trained' if run.train_shape_scale else 'masked'}, "
            f"λ_ss {run.lambda_ss:g}{', dense weights rebalanced' if run.rebalanced else ''}), {n_steps} steps"
        )
        from distill import checkpoint as ckpt

        partial = rdir.is_dir() and ckpt.latest_checkpoint(rdir) is not None
        if partial:  # an interrupted run continues from its newest checkpoint
            train(rcfg, rdir, steps=n_steps, policy=RunPolicy(resume=True), progress=progress)
        else:  # a fresh run (a folder left without any checkpoint is replaced)
            train(rcfg, rdir, steps=n_steps, progress=progress, policy=RunPolicy(force=rdir.exists()))
    models = [f"base=module:distill.model_source:base_source:config='{base_cfg}'"]
    models += [f"{name}={rdir}" for name, rdir in run_dirs.items()]
    eval_dir = out / "eval"
    echo("sweep: evaluating every run at its final checkpoint")
    run_evaluation(cfg.resolve(cfg.data.cohort), models, eval_dir, progress=progress)
    report_dir = out / "report"
    reported = "masked" if "masked" in run_dirs else runs[0].name
    write_report([eval_dir], "base", report_dir, train_log=run_dirs[reported] / "log.csv")
    md = [
        "# Shape/scale-constraint sweep\n",
        f"Config: `{base_cfg}` · {n_steps} steps per run · each run at its final checkpoint · "
        f"cohort `{cfg.resolve(cfg.data.cohort)}`\n",
        "| run | readout | λ_ss | dense weights (normal, depth, silh) |",
        "|---|---|---|---|",
    ]
    for run in runs:
        lc = run_config(cfg, run, rebalance).loss
        md.append(
            f"| {run.name} | {'trained' if run.train_shape_scale else 'masked'} | "
            f"{run.lambda_ss:g} | {lc.w_normal:g}, {lc.w_depth:g}, {lc.w_silh:g} |"
        )
    md += [
        "",
        "## Ablation (held-out infants)\n",
        (report_dir / "ablation.md").read_text()
        if (report_dir / "ablation.md").is_file()
        else "(one run: no ablation table)\n",
    ]
    md.append("## Loss composition (last validation step of each run's own log)\n")
    for name, rdir in run_dirs.items():
        comp = loss_composition(read_train_log(rdir / "log.csv"), split="val")
        table = loss_table(comp)
        write_text(report_dir / f"losses_{name}.md", to_markdown(table))
        write_text(report_dir / f"losses_{name}.csv", comp.to_csv(index=False))  # unrounded
        md += [f"### {name}\n", to_markdown(table)]
    path = out / "sweep.md"
    write_text(path, "\n".join(md))
    return path
