"""Statistics over infants: per-model summaries and paired tests against a baseline.

Every value here is one number per infant (the evaluate harness has already pooled that infant's
frames, cameras and recordings). NaN means "this infant has no value for this metric" and is
dropped: from a summary on its own, and from a paired test together with its partner.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from jaxtyping import Float

from mvbench.metrics.summary import Summary as Summary
from mvbench.metrics.summary import niqr as niqr
from mvbench.metrics.summary import summarize as summarize
from reports.metrics_meta import Direction, metric_meta

#: Below this many paired infants the two-sided exact test cannot reach p < 0.05 (2/2⁵ = 0.0625).
MIN_PAIRED_N = 6


@dataclass(frozen=True)
class Paired:
    """Paired comparison model vs baseline on the infants both have.

    Attributes:
        n_paired: infants with a finite value for both.
        improved / regressed / unchanged: counts, direction-aware (for lower-is-better metrics a
            smaller model value is an improvement).
        mean_diff / median_diff: of ``model − baseline`` (raw, not direction-signed).
        statistic / p_value: ``scipy.stats.wilcoxon(model, baseline)``, two-sided; NaN if n = 0.
        underpowered: n_paired < 6 or every difference is zero.
        note: a short human-readable reason when ``underpowered`` (or when scipy raised).
    """

    n_paired: int
    improved: int
    regressed: int
    unchanged: int
    mean_diff: float
    median_diff: float
    statistic: float
    p_value: float
    underpowered: bool
    note: str


def paired_wilcoxon(
    baseline: Float[np.ndarray, " infants"], model: Float[np.ndarray, " infants"], direction: Direction
) -> Paired:
    """Paired Wilcoxon signed-rank test of ``model`` against ``baseline`` (same infant order).

    Args:
        baseline, model: shape (infants,), aligned; an infant with NaN in either drops out.
        direction: ``"lower"`` or ``"higher"`` is better, for the improved/regressed counts.

    Returns:
        A :class:`Paired`. The p-value is whatever ``scipy.stats.wilcoxon`` gives (its defaults:
        two-sided, zero differences dropped, exact/normal approximation chosen by scipy); if scipy
        raises (e.g. every difference zero in some versions) p = 1.0 and ``note`` says so.
    """
    from scipy import stats

    b = np.asarray(baseline, dtype=float).ravel()
    m = np.asarray(model, dtype=float).ravel()
    if b.shape != m.shape:
        raise ValueError(f"baseline and model differ in length: {b.shape} vs {m.shape}")
    ok = np.isfinite(b) & np.isfinite(m)
    b, m = b[ok], m[ok]
    d = m - b
    n = int(d.size)
    better = -d if direction == "lower" else d
    improved, regressed = int(np.sum(better > 0)), int(np.sum(better < 0))
    unchanged = n - improved - regressed
    nan = float("nan")
    mean_diff = float(np.mean(d)) if n else nan
    median_diff = float(np.median(d)) if n else nan
    notes = []
    if n == 0:
        return Paired(0, 0, 0, 0, nan, nan, nan, nan, True, "no infants in common")
    if n < MIN_PAIRED_N:
        notes.append(f"n={n} < {MIN_PAIRED_N}: p < 0.05 unreachable")
    if np.all(d == 0):
        notes.append("all differences zero")
    try:
        with warnings.catch_warnings():
            # scipy warns (and returns p = 1) when every difference is zero; that case is flagged.
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.simplefilter("ignore", UserWarning)
            res = stats.wilcoxon(m, b, alternative="two-sided")
        statistic, p = float(res.statistic), float(res.pvalue)
        if np.isnan(p) and np.all(d == 0):
            p = 1.0
            notes.append("scipy gave NaN; p set to 1.0")
    except ValueError as exc:
        statistic, p = nan, 1.0
        notes.append(f"scipy raised ({exc}); p set to 1.0")
    return Paired(
        n_paired=n,
        improved=improved,
        regressed=regressed,
        unchanged=unchanged,
        mean_diff=mean_diff,
        median_diff=median_diff,
        statistic=statistic,
        p_value=p,
        underpowered=bool(n < MIN_PAIRED_N or np.all(d == 0)),
        note="; ".join(notes),
    )


def significance_mark(p: float) -> str:
    """``***`` p < 0.001, ``**`` p < 0.01, ``*`` p < 0.05, else ``""`` (NaN → ``""``)."""
    if not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


def _wide(per_infant: pd.DataFrame, metric: str) -> pd.DataFrame:
    """(subjects × models) table of one metric's values; missing pairs are NaN."""
    sub = per_infant[per_infant["metric"] == metric]
    return sub.pivot_table(index="subject", columns="model", values="value", aggfunc="first", dropna=False)


def summary_table(per_infant: pd.DataFrame) -> pd.DataFrame:
    """One :class:`Summary` row per (model, metric).

    Args:
        per_infant: long table with columns ``model, subject, metric, value``.

    Returns:
        DataFrame with columns ``model, metric, n, median, niqr, mean, std, sem`` in the order
        models and metrics first appear.
    """
    rows = []
    models = list(dict.fromkeys(per_infant["model"]))
    metrics = list(dict.fromkeys(per_infant["metric"]))
    grouped = {k: g["value"].to_numpy(float) for k, g in per_infant.groupby(["model", "metric"])}
    for model in models:
        for metric in metrics:
            if (model, metric) in grouped:
                rows.append({"model": model, "metric": metric, **asdict(summarize(grouped[(model, metric)]))})
    return pd.DataFrame(rows, columns=["model", "metric", *Summary.__dataclass_fields__])


def comparison_table(per_infant: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """One :class:`Paired` row per (non-baseline model, metric), infants matched by subject.

    Returns:
        DataFrame with columns ``model, metric, baseline`` and the :class:`Paired` fields.
    """
    rows = []
    models = [m for m in dict.fromkeys(per_infant["model"]) if m != baseline]
    for metric in dict.fromkeys(per_infant["metric"]):
        wide = _wide(per_infant, metric)
        if baseline not in wide:
            continue
        direction = metric_meta(metric).direction
        for model in models:
            if model not in wide:
                continue
            res = paired_wilcoxon(wide[baseline].to_numpy(float), wide[model].to_numpy(float), direction)
            rows.append({"model": model, "metric": metric, "baseline": baseline, **asdict(res)})
    cols = ["model", "metric", "baseline", *Paired.__dataclass_fields__]
    return pd.DataFrame(rows, columns=cols)


def stats_table(per_infant: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """Summaries joined with the paired comparison (comparison columns empty for the baseline)."""
    summ = summary_table(per_infant)
    comp = comparison_table(per_infant, baseline)
    out = summ.merge(comp, on=["model", "metric"], how="left")
    out["baseline"] = baseline
    for col in ("n_paired", "improved", "regressed", "unchanged"):
        out[col] = out[col].astype("Int64")  # stays integer; empty for the baseline's rows
    out["underpowered"] = out["underpowered"].astype("boolean")
    return out


def headline(
    per_infant: pd.DataFrame, baseline: str, model: str, metrics: list[str]
) -> dict[str, dict[str, float]]:
    """The demo's headline: per metric, the median over infants of ``baseline`` and ``model`` and the
    paired Wilcoxon p of ``model`` against ``baseline``.

    Args:
        per_infant: long table with columns ``model, subject, metric, value``.
        baseline, model: the two model labels compared.
        metrics: metric ids.

    Returns:
        ``{metric: {"base": median, "distilled": median, "p": p_value}}``; NaN where a model has no
        finite value or there is no pair to test.
    """
    comp = comparison_table(per_infant, baseline)
    out = {}
    for metric in metrics:
        sub = per_infant[per_infant["metric"] == metric]
        row = comp[(comp["model"] == model) & (comp["metric"] == metric)]
        out[metric] = {
            "base": summarize(sub.loc[sub["model"] == baseline, "value"].to_numpy(float)).median,
            "distilled": summarize(sub.loc[sub["model"] == model, "value"].to_numpy(float)).median,
            "p": float(row["p_value"].iloc[0]) if len(row) else float("nan"),
        }
    return out
