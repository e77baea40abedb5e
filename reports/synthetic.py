"""A synthetic ``per_infant.csv`` table with known differences, for tests and demos."""

from __future__ import annotations

import numpy as np
import pandas as pd

from reports.metrics_meta import METRICS

#: (baseline centre, spread across infants, improvement of "ours" in the better direction).
_PLAUSIBLE = {
    "reproj_px": (39.8, 5.7, 3.0),
    "gc5": (0.15, 0.06, 0.03),
    "gc10": (0.31, 0.12, 0.05),
    "pck2_body": (0.04, 0.02, 0.03),
    "pck5_body": (0.09, 0.04, 0.10),
    "pck10_body": (0.216, 0.08, 0.2),
    "pck2_face": (0.05, 0.02, 0.03),
    "pck5_face": (0.10, 0.03, 0.10),
    "pck10_face": (0.219, 0.03, 0.2),
    "pck10_all": (0.218, 0.04, 0.2),
    "pa_mpjpe_core11_mm": (25.5, 5.4, 3.3),
    "pa_mpjpe_core13_mm": (33.4, 20.8, 8.0),
    "pa_mpjpe_mhr70_mm": (27.3, 10.1, 3.6),
}


def synthetic_per_infant(
    n_infants: int = 11,
    models: tuple[str, str] = ("base", "ours"),
    regress: dict[str, list[int]] | None = None,
    seed: int = 0,
) -> pd.DataFrame:
    """Long table ``model, subject, metric, value, n`` for two models on ``n_infants`` infants.

    The second model is better than the first by the metric's improvement (with per-infant noise
    smaller than it), except for the infants listed in ``regress[metric]`` (indices), which get
    worse by the same amount.

    Returns:
        DataFrame in the evaluate harness's long form; subjects ``s01, s02, ...``.
    """
    rng = np.random.default_rng(seed)
    regress = {"reproj_px": [2, 6], "pa_mpjpe_core11_mm": [4]} if regress is None else regress
    subjects = [f"s{i + 1:02d}" for i in range(n_infants)]
    rows = []
    for metric, (centre, spread, gain) in _PLAUSIBLE.items():
        lower = METRICS[metric].lower_is_better
        base = np.maximum(centre + spread * rng.standard_normal(n_infants), 0.2 * centre)
        step = gain * (1.0 + 0.4 * rng.uniform(-1, 1, n_infants))
        sign = np.ones(n_infants)
        sign[[i for i in regress.get(metric, []) if i < n_infants]] = -1.0
        ours = base + (-1.0 if lower else 1.0) * sign * step
        n = rng.integers(200, 2000, n_infants)
        for model, vals in zip(models, (base, ours)):
            rows += [
                {"model": model, "subject": s, "metric": metric, "value": float(v), "n": int(k)}
                for s, v, k in zip(subjects, vals, n)
            ]
    return pd.DataFrame(rows)
