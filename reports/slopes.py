"""Per-infant slope plots, baseline → model.

One panel per metric; one thin line per infant from the baseline's value (x = 0) to the model's
(x = 1); the cohort mean ± 1 SEM as a heavy black line with error bars. Lower-is-better panels
have the y-axis inverted so "up = better" everywhere; infants that regress are red. Each panel's
title gives the metric with its unit and the improved / regressed counts, its y-axis the value
with its unit; a legend under the panels says what the lines are. Only infants with a finite value
for both models are drawn (the same pairs the Wilcoxon test uses).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pandas as pd

from reports.metrics_meta import metric_meta
from reports.stats import paired_wilcoxon, significance_mark

if TYPE_CHECKING:
    from matplotlib.figure import Figure

REGRESS_COLOR = "tab:red"
IMPROVE_COLOR = "0.55"
MEAN_COLOR = "black"
MEAN_LINEWIDTH = 3.0
INFANT_LINEWIDTH = 1.0


def _pairs(per_infant: pd.DataFrame, baseline: str, model: str, metric: str):
    sub = per_infant[(per_infant["metric"] == metric) & per_infant["model"].isin([baseline, model])]
    wide = sub.pivot_table(index="subject", columns="model", values="value", aggfunc="first")
    if baseline not in wide or model not in wide:
        return None
    wide = wide[[baseline, model]].dropna()
    return wide.index.to_list(), wide[baseline].to_numpy(float), wide[model].to_numpy(float)


def slope_figure(
    per_infant: pd.DataFrame,
    baseline: str,
    model: str,
    metrics: Sequence[str] | None = None,
    ncols: int = 4,
) -> Figure:
    """Draw the slope plot of ``model`` against ``baseline``.

    Args:
        per_infant: long table ``model, subject, metric, value`` (NaN values dropped per pair).
        baseline, model: model names in ``per_infant``.
        metrics: panel order (default: every metric both models have, in order of appearance).
        ncols: panels per row.

    Returns:
        A :class:`matplotlib.figure.Figure` (Agg canvas, not shown). Infant lines carry
        ``gid="infant:<subject>"``, the mean line ``gid="cohort_mean"``.

    Raises:
        ValueError: no metric has paired infants.
    """
    from matplotlib.figure import Figure

    if metrics is None:
        metrics = list(dict.fromkeys(per_infant["metric"]))
    panels = []
    for metric in metrics:
        got = _pairs(per_infant, baseline, model, metric)
        if got is not None and len(got[0]):
            panels.append((metric, *got))
    if not panels:
        raise ValueError(f"no metric has infants scored by both {baseline!r} and {model!r}")
    ncols = min(ncols, len(panels))
    nrows = int(np.ceil(len(panels) / ncols))
    fig = Figure(figsize=(3.0 * ncols, 3.2 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, (metric, subjects, b, m) in zip(axes, panels):
        _panel(ax, metric, subjects, b, m, baseline, model)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle(f"{baseline} → {model}: per-infant change (up = better)")
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    return fig


MEAN_LABEL = "cohort mean ± 1 SEM"


def _legend_handles() -> list:
    from matplotlib.lines import Line2D

    return [
        Line2D([], [], color=IMPROVE_COLOR, lw=INFANT_LINEWIDTH, marker="o", ms=2.5, label="one infant"),
        Line2D(
            [], [], color=REGRESS_COLOR, lw=INFANT_LINEWIDTH, marker="o", ms=2.5, label="one infant, worse"
        ),
        Line2D([], [], color=MEAN_COLOR, lw=MEAN_LINEWIDTH, marker="s", ms=5, label=MEAN_LABEL),
    ]


def _panel(ax, metric, subjects, b, m, baseline, model) -> None:
    meta = metric_meta(metric)
    res = paired_wilcoxon(b, m, meta.direction)
    better = (b - m) if meta.lower_is_better else (m - b)
    for subject, yb, ym, g in zip(subjects, b, m, better):
        ax.plot(
            [0, 1],
            [yb, ym],
            color=REGRESS_COLOR if g < 0 else IMPROVE_COLOR,
            lw=INFANT_LINEWIDTH,
            alpha=0.9,
            marker="o",
            ms=2.5,
            gid=f"infant:{subject}",
            zorder=2,
        )
    n = len(b)
    means = np.array([b.mean(), m.mean()])
    sems = np.array([b.std(ddof=1), m.std(ddof=1)]) / np.sqrt(n) if n > 1 else np.zeros(2)
    container = ax.errorbar(
        [0, 1],
        means,
        yerr=sems,
        color=MEAN_COLOR,
        lw=MEAN_LINEWIDTH,
        capsize=4,
        capthick=MEAN_LINEWIDTH / 1.5,
        marker="s",
        ms=5,
        zorder=3,
    )
    container.lines[0].set_gid("cohort_mean")
    ax.set_xticks([0, 1], [baseline, model], fontsize=8)
    ax.set_xlim(-0.25, 1.25)
    if meta.lower_is_better:
        ax.invert_yaxis()
    mark = significance_mark(res.p_value)
    p = f"p={res.p_value:.2g}{mark}" if np.isfinite(res.p_value) else "p=n/a"
    ax.set_title(
        f"{meta.label} {meta.arrow}\nimproved {res.improved} · regressed {res.regressed} · {p}", fontsize=9
    )
    ax.set_ylabel(meta.axis or meta.label, fontsize=7)
    ax.grid(axis="y", alpha=0.3)


def save_figure(fig: Figure, stem: str | os.PathLike) -> list[Path]:
    """Write ``stem.png`` (150 dpi) and ``stem.pdf`` atomically; return both paths."""
    from mvbench.io import atomic_path

    out = []
    for ext, kw in (("png", {"dpi": 150}), ("pdf", {})):
        path = Path(f"{stem}.{ext}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext, **kw)
        out.append(path)
    return out
