"""Across-infant summary statistics: median, nIQR, mean, std, SEM of one value per
infant. The one definition that the evaluate harness's ``summary.csv`` and the report's tables use."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

#: 1 / (2·Φ⁻¹(0.75)): scales an IQR to a normal distribution's standard deviation.
NIQR_FACTOR = 0.7413


@dataclass(frozen=True)
class Summary:
    """Across-infant summary of one metric for one model. NaN where ``n`` is too small."""

    n: int
    median: float
    niqr: float
    mean: float
    std: float
    sem: float


def niqr(values: Float[np.ndarray, "..."]) -> float:
    """Normalised IQR, 0.7413·(Q75 − Q25), numpy's default linear percentiles; NaNs dropped
    (NaN when nothing is left)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan")
    q25, q75 = np.percentile(v, [25, 75])
    return float(NIQR_FACTOR * (q75 - q25))


def summarize(values: Float[np.ndarray, " infants"]) -> Summary:
    """Summarise one model's per-infant values.

    Args:
        values: one value per infant, NaN for missing infants (dropped).

    Returns:
        median, nIQR, mean, sample std (ddof = 1, NaN for n < 2), SEM = std/√n, n (all NaN and
        n = 0 when no value is finite).
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        nan = float("nan")
        return Summary(0, nan, nan, nan, nan, nan)
    std = float(np.std(v, ddof=1)) if n > 1 else float("nan")
    return Summary(
        n=n, median=float(np.median(v)), niqr=niqr(v), mean=float(np.mean(v)), std=std, sem=std / np.sqrt(n)
    )
