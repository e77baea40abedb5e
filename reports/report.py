"""``write_report``: everything ``mvbench report`` writes, and an ``index.md`` showing it together.

Outputs in ``out_dir`` (all written atomically):

- ``main.md``, ``main.tex`` (booktabs fragment), ``main_standalone.tex`` (compilable document),
  ``main.csv`` — the main table;
- ``stats.csv`` — every (model, metric) summary and, for non-baseline models, the paired
  Wilcoxon test vs the baseline (none for a self-agreement: ``note`` says so);
- ``slopes_<model>.png`` / ``.pdf`` — one slope plot per non-baseline model, except the models that
  are the 3D reference's own source (their teacher agreement is with themselves; see
  :mod:`reports.tables`);
- ``ablation.md/.tex/.csv`` — when there are two or more non-baseline models;
- ``losses.md/.tex/.csv`` — when a training log is given;
- ``index.md`` — links and images, relative to ``out_dir``.
"""

from __future__ import annotations

import dataclasses

import os
import re
from pathlib import Path
from typing import Sequence

from mvbench.io import write_text
from mvbench.errors import InputError
from reports.losses import loss_composition, loss_table, read_train_log
from reports.metrics_meta import ABLATION_METRICS, MAIN_ROWS, metric_meta
from reports.render import Table, to_csv, to_latex, to_markdown
from reports.results import load_results, reference_methods, reference_models as recorded_reference_models
from reports.slopes import save_figure, slope_figure
from reports.stats import stats_table
from reports.tables import ablation_table, main_table, read_published, wilcoxon_table


def slug(name: str) -> str:
    """A file-name-safe form of a model name (``dir/model v2`` → ``dir_model_v2``)."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", name).strip("_") or "model"


def _write_table(table: Table, out_dir: Path, stem: str, standalone: bool = False) -> None:
    write_text(out_dir / f"{stem}.md", to_markdown(table))
    write_text(out_dir / f"{stem}.tex", to_latex(table))
    if standalone:
        write_text(out_dir / f"{stem}_standalone.tex", to_latex(table, standalone=True))
    write_text(out_dir / f"{stem}.csv", to_csv(table))


def _links(stem: str, standalone: bool = False) -> str:
    extra = f" · [LaTeX document]({stem}_standalone.tex)" if standalone else ""
    return f"[Markdown]({stem}.md) · [LaTeX]({stem}.tex){extra} · [CSV]({stem}.csv)\n"


def write_report(
    results_dirs: Sequence[str | os.PathLike],
    baseline: str,
    out_dir: str | os.PathLike,
    published: str | os.PathLike | None = None,
    train_log: str | os.PathLike | None = None,
    metrics: Sequence[str] | None = None,
    reference_models: Sequence[str] | None = None,
) -> Path:
    """Write the full report for ``results_dirs`` against ``baseline``.

    Args:
        results_dirs: directories each holding a ``per_infant.csv`` (see
            :func:`reports.results.load_results` for how repeated models are merged).
        baseline: model name every other model is compared with.
        out_dir: output directory (created).
        published: optional TOML/CSV of published values (:func:`reports.tables.read_published`).
        train_log: optional training log for the loss-composition table
            (:mod:`reports.losses`; the last ``val`` step, else the last ``train`` step).
        metrics: metric ids for the ablation columns and slope panels (default: the paper's
            ablation columns, and every metric present for the slope panels).
        reference_models: the models that are the 3D reference's own source (default: what the
            results' ``manifest.json`` records).

    Returns:
        Path of ``out_dir/index.md``.

    Raises:
        InputError: a missing/invalid ``per_infant.csv``, an unknown baseline or metric id.
    """
    out_dir = Path(out_dir)
    per_infant = load_results(results_dirs)
    models = list(dict.fromkeys(per_infant["model"]))
    if baseline not in models:
        raise InputError(None, f"baseline {baseline!r} not among models: {', '.join(models)}")
    others = [m for m in models if m != baseline]
    present = list(dict.fromkeys(per_infant["metric"]))
    if metrics:
        unknown = [m for m in metrics if m not in present]
        if unknown:
            raise InputError(None, f"metric {unknown[0]!r} not in results: {', '.join(present)}")
    pub = read_published(published) if published is not None else None
    losses = None
    if train_log is not None:  # read every input before writing anything
        log = read_train_log(train_log)
        split = "val" if (log["split"] == "val").any() else "train"
        try:
            losses = loss_table(loss_composition(log, split=split))
        except ValueError as exc:
            raise InputError(train_log, str(exc)) from None
    refs = recorded_reference_models(results_dirs) if reference_models is None else list(reference_models)
    unknown = [m for m in refs if m not in models]
    if reference_models is not None and unknown:
        raise InputError(None, f"reference model {unknown[0]!r} not among models: {', '.join(models)}")
    refs = [m for m in refs if m in models]
    out_dir.mkdir(parents=True, exist_ok=True)

    stats = _without_self_agreement(stats_table(per_infant, baseline), baseline, refs)
    write_text(out_dir / "stats.csv", stats.to_csv(index=False))
    main = main_table(per_infant, baseline, others, published=pub, reference_models=refs)
    methods = reference_methods(results_dirs)
    if methods:  # the reference and its settings, which every multi-view number depends on
        main = dataclasses.replace(main, caption=f"{main.caption} 3D reference: {'; '.join(methods)}.")
    _write_table(main, out_dir, "main", standalone=True)

    n_subjects = per_infant["subject"].nunique()
    md = [
        "# mvbench report\n",
        f"Baseline: **{baseline}** · models: {', '.join(others) or '(none)'} · "
        f"{n_subjects} infant{'' if n_subjects == 1 else 's'} · results: "
        f"{', '.join(str(d) for d in results_dirs)}\n",
        "## Main table\n",
        to_markdown(main),
        _links("main", standalone=True),
    ]
    main_ids = {m for _, ids in MAIN_ROWS for m in ids}
    extra = [m for m in present if m not in main_ids]
    if extra:
        md.append(
            f"Metrics not in the main table (see stats.csv): "
            f"{', '.join(metric_meta(m).label for m in extra)}\n"
        )

    comp = stats[(stats["model"] != baseline) & (stats["note"] != SELF_AGREEMENT)].dropna(subset=["n_paired"])
    if len(comp):
        md += [
            "## Paired tests vs baseline\n",
            "Paired Wilcoxon signed-rank (scipy.stats.wilcoxon, two-sided) on the infants both "
            "models have; improved/regressed are direction-aware. Underpowered: fewer than 6 "
            "pairs (p < 0.05 unreachable) or no non-zero difference.\n",
            to_markdown(wilcoxon_table(comp)),
            "All statistics: [stats.csv](stats.csv)\n",
        ]

    if others:
        md.append("## Per-infant slope plots\n")
        md.append(
            "One line per infant from the baseline to the model (red: worse); the heavy black line is the "
            "cohort mean ± 1 SEM (the table shows medians for the teacher-agreement rows). Lower-is-better "
            "panels are inverted: up is better everywhere.\n"
        )
    for model in others:
        if model in refs:
            md.append(
                f"*{model}: no slope plot (the 3D reference's own source: its teacher agreement is with "
                f"itself; its multi-view rows are in the main table).*\n"
            )
            continue
        panels = metrics or list(dict.fromkeys(per_infant["metric"]))
        if baseline in refs:  # against a self-agreement baseline only the multi-view panels mean anything
            panels = [m for m in panels if not metric_meta(m).teacher_agreement]
        try:
            fig = slope_figure(per_infant, baseline, model, metrics=panels)
        except ValueError as exc:
            md.append(f"*{model}: no slope plot ({exc}).*\n")
            continue
        stem = f"slopes_{slug(model)}"
        save_figure(fig, out_dir / stem)
        md.append(f"### {baseline} → {model}\n\n![{model} vs {baseline}]({stem}.png)\n\n[PDF]({stem}.pdf)\n")

    if len(others) >= 2:
        abl = ablation_table(
            per_infant, baseline, others, metrics=metrics or ABLATION_METRICS, reference_models=refs
        )
        _write_table(abl, out_dir, "ablation")
        md += ["## Ablation\n", to_markdown(abl), _links("ablation")]

    if losses is not None:
        _write_table(losses, out_dir, "losses")
        md += ["## Loss composition\n", to_markdown(losses), _links("losses")]

    index = out_dir / "index.md"
    write_text(index, "\n".join(md))
    return index


SELF_AGREEMENT = "the 3D reference's own source: agreement with itself, not tested"


def _without_self_agreement(stats, baseline: str, refs: Sequence[str]):
    """``stats`` with no paired test on a teacher-agreement metric where the model or the baseline
    is the reference's own source (the test would compare an agreement with itself)."""
    teacher = stats["metric"].map(lambda m: metric_meta(m).teacher_agreement)
    mine = teacher & (stats["model"].isin(refs) | (baseline in refs)) & (stats["model"] != baseline)
    stats = stats.copy()
    for col in ("statistic", "p_value", "mean_diff", "median_diff"):
        stats.loc[mine, col] = float("nan")
    stats.loc[mine, "note"] = SELF_AGREEMENT
    return stats
