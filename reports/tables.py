"""The paper's tables from per-infant values: the main table and the ablation table.

Cells show ``mean ± std`` for multi-view rows and ``median (nIQR)`` for teacher-agreement rows.
The best value is bold, direction-aware, judged on the statistic shown *as printed* (rounded to the
row's format), so printed ties are all bold. Marks (``*`` p < 0.05, ``**`` p < 0.01, ``***`` p <
0.001) come from the paired Wilcoxon test against the baseline.

A model that is the 3D reference's own source (``reference_models``: evaluate's ``keypoints:<the
reference source>``) agrees with itself on every teacher-agreement metric: those cells say
"reference", are never bold and carry no mark, and when the baseline is such a model no other
model's teacher-agreement cell carries a mark either (it would be a test against a self-agreement).
Its multi-view rows are scored like any model's.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from mvbench.errors import InputError
from reports.metrics_meta import (
    ABLATION_METRICS,
    MAIN_ROWS,
    MetricMeta,
    latex_escape,
    metric_meta,
)
from reports.render import Cell, Table
from reports.stats import comparison_table, significance_mark, summary_table

DASH = Cell("—", latex="---")
REFERENCE = "reference"  # the cell of a self-agreement


def read_published(path: str | os.PathLike) -> pd.DataFrame:
    """Published reference values from a TOML or CSV file.

    TOML: an array of tables ``[[published]]`` with ``model``, ``metric``, ``value`` and optional
    ``spread`` (std for mean ± std rows, nIQR for median rows). CSV: columns
    ``model, metric, value[, spread]``.

    Returns:
        DataFrame ``model, metric, value, spread`` (spread NaN where not given).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder; give the published-values file (.toml or .csv)")
    if not path.is_file():
        raise InputError(path, "published-values file not found")
    if path.suffix.lower() == ".toml":
        from mvbench.io import read_toml

        data = read_toml(path, "published-values file")
        entries = data.get("published")
        if not isinstance(entries, list):
            raise InputError(path, "expected [[published]] entries with model, metric, value")
        df = pd.DataFrame(entries)
    else:
        try:
            df = pd.read_csv(path, dtype={"model": str, "metric": str})
        except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise InputError(path, f"not a readable CSV ({type(exc).__name__})") from None
    for col in ("model", "metric", "value"):
        if col not in df.columns:
            raise InputError(path, f"missing '{col}' (need model, metric, value[, spread])")
    if "spread" not in df.columns:
        df["spread"] = np.nan
    try:
        df["value"] = df["value"].astype(float)
        df["spread"] = pd.to_numeric(df["spread"], errors="raise").astype(float)
    except (TypeError, ValueError):
        raise InputError(path, "value/spread must be numbers") from None
    from reports.results import refuse_infinite

    toml = path.suffix.lower() == ".toml"
    refuse_infinite(
        df,
        ("value", "spread"),
        path,
        lines=list(range(1, len(df) + 1)) if toml else None,
        what="[[published]] entry" if toml else "line",
    )
    return df[["model", "metric", "value", "spread"]].reset_index(drop=True)


def _fmt(meta: MetricMeta, centre: float, spread: float) -> Cell:
    """``mean ± std`` or ``median (nIQR)``; centre only when spread is NaN; dash when NaN."""
    if not np.isfinite(centre):
        return Cell(DASH.text, DASH.latex)
    c = format(centre, meta.fmt)
    if not np.isfinite(spread):
        return Cell(c)
    s = format(spread, meta.spread_fmt)
    if meta.statistic == "mean_std":
        return Cell(f"{c} ± {s}", latex=rf"{c} $\pm$ {s}")
    return Cell(f"{c} ({s})")


def _centre_spread(meta: MetricMeta, row) -> tuple[float, float]:
    if meta.statistic == "mean_std":
        return float(row["mean"]), float(row["std"])
    return float(row["median"]), float(row["niqr"])


def _mark_best(meta: MetricMeta, cells: list[Cell], centres: list[float]) -> None:
    """Bold every cell whose printed centre equals the best printed centre."""
    shown = np.array([float(format(c, meta.fmt)) if np.isfinite(c) else np.nan for c in centres])
    if not np.isfinite(shown).any():
        return
    best = np.nanmin(shown) if meta.lower_is_better else np.nanmax(shown)
    for cell, v in zip(cells, shown):
        cell.bold = bool(np.isfinite(v) and v == best)


class _Lookup:
    """Summaries, comparisons and published values, keyed by (model, metric)."""

    def __init__(
        self,
        per_infant: pd.DataFrame,
        baseline: str,
        published: pd.DataFrame | None,
        reference_models: Sequence[str] = (),
    ):
        self.baseline = baseline
        self.refs = set(reference_models)
        self.summ = {
            (r.model, r.metric): r._asdict() for r in summary_table(per_infant).itertuples(index=False)
        }
        self.comp = {
            (r.model, r.metric): r._asdict()
            for r in comparison_table(per_infant, baseline).itertuples(index=False)
        }
        self.pub = (
            {}
            if published is None
            else {(r.model, r.metric): (r.value, r.spread) for r in published.itertuples(index=False)}
        )

    def cell(self, model: str, metric: str, published: bool = False) -> tuple[Cell, float]:
        meta = metric_meta(metric)
        if published:
            centre, spread = self.pub.get((model, metric), (np.nan, np.nan))
            return _fmt(meta, centre, spread), centre
        row = self.summ.get((model, metric))
        if row is None:
            return Cell(DASH.text, DASH.latex), np.nan
        centre, spread = _centre_spread(meta, row)
        if meta.teacher_agreement and model in self.refs and np.isfinite(centre):
            return Cell(REFERENCE, latex=rf"\textit{{{REFERENCE}}}"), np.nan
        cell = _fmt(meta, centre, spread)
        comp = self.comp.get((model, metric))
        if comp is not None and not (meta.teacher_agreement and self.baseline in self.refs):
            cell.mark = significance_mark(comp["p_value"])
        return cell, centre

    def reference_note(self, models: Sequence[str]) -> str:
        """The caption's sentence on the models that are the reference's source (empty if none)."""
        refs = [m for m in models if m in self.refs]
        if not refs:
            return ""
        return (
            f" {', '.join(refs)}: the 3D reference's own source, so its teacher agreement is with itself "
            f'("{REFERENCE}", not ranked or tested).'
        )


def _columns(per_infant: pd.DataFrame, baseline: str, models: Sequence[str] | None) -> list[str]:
    present = list(dict.fromkeys(per_infant["model"]))
    if baseline not in present:
        raise InputError(None, f"baseline {baseline!r} not among models: {', '.join(present)}")
    models = [m for m in (models or present) if m != baseline]
    unknown = [m for m in models if m not in present]
    if unknown:
        raise InputError(None, f"model {unknown[0]!r} not among models: {', '.join(present)}")
    return [baseline, *models]


def _header_cell(name: str, published: bool = False) -> Cell:
    return Cell(
        name + (" †" if published else ""), latex=latex_escape(name) + (r"$^\dagger$" if published else "")
    )


def main_table(
    per_infant: pd.DataFrame,
    baseline: str,
    models: Sequence[str] | None = None,
    published: pd.DataFrame | None = None,
    reference_models: Sequence[str] = (),
) -> Table:
    """The paper's main table: metric rows grouped, one column per model (baseline first).

    Args:
        per_infant: long table ``model, subject, metric, value``.
        baseline: the model every other model is tested against.
        models: the other models, in column order (default: all, in order of appearance).
        published: from :func:`read_published`; each of its models becomes a column after the
            evaluated ones (header marked †), without significance marks.
        reference_models: the models that are the 3D reference's source (see the module docstring).

    Returns:
        A :class:`~reports.render.Table`; rows whose metric has no value anywhere are left out.
    """
    cols = _columns(per_infant, baseline, models)
    pub_models = [] if published is None else list(dict.fromkeys(published["model"]))
    look = _Lookup(per_infant, baseline, published, reference_models)
    header = (
        [Cell("Metric")]
        + [_header_cell(m) for m in cols]
        + [_header_cell(m, published=True) for m in pub_models]
    )
    have = set(per_infant.loc[per_infant["value"].notna(), "metric"])
    if published is not None:
        have |= set(published["metric"])
    sections = []
    for group, metric_ids in MAIN_ROWS:
        rows = []
        for metric in metric_ids:
            if metric not in have:
                continue
            meta = metric_meta(metric)
            pairs = [look.cell(m, metric) for m in cols] + [
                look.cell(m, metric, published=True) for m in pub_models
            ]
            cells = [p[0] for p in pairs]
            _mark_best(meta, cells, [p[1] for p in pairs])
            label = Cell(f"{meta.label} {meta.arrow}", latex=f"{meta.latex} {meta.latex_arrow}")
            rows.append([label, *cells])
        if rows:
            sections.append((group, rows))
    caption = (
        f"Per-infant values summarised across infants; baseline {baseline}. "
        "Multi-view rows: mean ± std; teacher-agreement rows: median (nIQR). "
        "Best per row in bold; * p<0.05, ** p<0.01, *** p<0.001 (paired Wilcoxon vs "
        "baseline)." + (" † published values." if pub_models else "") + look.reference_note(cols)
    )
    return Table(header=header, sections=sections, caption=caption)


def ablation_table(
    per_infant: pd.DataFrame,
    baseline: str,
    runs: Sequence[str] | None = None,
    metrics: Sequence[str] = ABLATION_METRICS,
    reference_models: Sequence[str] = (),
) -> Table:
    """Several runs against one baseline: one row per run (baseline first), one column per metric.

    Each metric column shows its default statistic (see :mod:`reports.metrics_meta`); best per
    column in bold; marks from the paired Wilcoxon test against the baseline.
    """
    rows_models = _columns(per_infant, baseline, runs)
    present = set(per_infant["metric"])
    metrics = [m for m in metrics if m in present]
    if not metrics:
        raise InputError(None, "none of the chosen metrics is in the results")
    look = _Lookup(per_infant, baseline, None, reference_models)
    grid = [[look.cell(model, metric) for metric in metrics] for model in rows_models]
    for j, metric in enumerate(metrics):
        _mark_best(metric_meta(metric), [r[j][0] for r in grid], [r[j][1] for r in grid])
    header = [Cell("Run")] + [
        Cell(
            f"{metric_meta(m).label} {metric_meta(m).arrow}",
            latex=f"{metric_meta(m).latex} {metric_meta(m).latex_arrow}",
        )
        for m in metrics
    ]
    rows = [[_header_cell(model)] + [c for c, _ in r] for model, r in zip(rows_models, grid)]
    caption = (
        f"Runs against baseline {baseline}; best per column in bold; "
        "* p<0.05, ** p<0.01, *** p<0.001 (paired Wilcoxon vs baseline)." + look.reference_note(rows_models)
    )
    return Table(header=header, sections=[(None, rows)], caption=caption)


def wilcoxon_table(comparisons: pd.DataFrame) -> Table:
    """The paired tests as a table: model, metric, n, improved, regressed, p, note."""
    header = [Cell(h) for h in ("Model", "Metric", "n", "improved", "regressed", "p", "note")]
    rows = []
    for r in comparisons.itertuples(index=False):
        p = "—" if not np.isfinite(r.p_value) else f"{r.p_value:.3g}"
        note = ("underpowered: " if r.underpowered else "") + (r.note or "")
        rows.append(
            [
                Cell(str(r.model)),
                Cell(metric_meta(r.metric).label),
                Cell(str(int(r.n_paired))),
                Cell(str(int(r.improved))),
                Cell(str(int(r.regressed))),
                Cell(p, mark=significance_mark(r.p_value)),
                Cell(note),
            ]
        )
    return Table(header=header, sections=[(None, rows)], align="llccccl")
