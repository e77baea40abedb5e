"""Loss-composition table from a training log (the paper's Table 3).

Log schema (written by the trainer, read here): long rows, one per (step, split, loss term),
as CSV with header ``step,split,term,value,weight`` or as JSONL with one object per line with
those keys. ``split`` is ``train`` or ``val``; ``value`` is the unweighted term; ``weight`` its
weight in the objective. Extra columns/keys are ignored.

The table shows, at the last logged step of the chosen split, each term's value, weight,
weighted value (weight × value) and its share of the total (%), plus a total row. A logged
term named ``total`` (any case) is the trainer's own sum: it is left out so nothing counts twice.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from mvbench.errors import InputError
from reports.metrics_meta import latex_escape
from reports.render import Cell, Table

LOG_COLUMNS = ("step", "split", "term", "value", "weight")


def read_train_log(path: str | os.PathLike) -> pd.DataFrame:
    """Read a training log (``.csv`` or ``.jsonl``/``.json`` lines) into the long schema.

    Returns:
        DataFrame ``step`` (int), ``split`` (str), ``term`` (str), ``value``, ``weight`` (float).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder; give the training log file (log.csv or log.jsonl of a run)")
    if not path.is_file():
        raise InputError(path, "training log not found")
    lines = None
    if path.suffix.lower() in (".jsonl", ".json", ".ndjson"):
        rows, lines = [], []
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                raise InputError(path, f"line {i}: not JSON") from None
            lines.append(i)
        df = pd.DataFrame(rows)
    else:
        try:
            df = pd.read_csv(path)
        except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise InputError(path, f"not a readable CSV ({type(exc).__name__})") from None
    missing = [c for c in LOG_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(path, f"missing {', '.join(missing)}; need {', '.join(LOG_COLUMNS)}")
    df = df[list(LOG_COLUMNS)].copy()
    try:
        df["step"] = df["step"].astype(int)
        df["value"] = df["value"].astype(float)
        df["weight"] = df["weight"].astype(float)
    except (TypeError, ValueError):
        raise InputError(path, "step, value and weight must be numbers") from None
    from reports.results import refuse_infinite

    refuse_infinite(df, ("value", "weight"), path, lines=lines)
    df["split"] = df["split"].astype(str)
    df["term"] = df["term"].astype(str)
    return df


def loss_composition(log: pd.DataFrame, split: str = "val", step: int | None = None) -> pd.DataFrame:
    """Each term's share of the objective at one step.

    Args:
        log: long log from :func:`read_train_log`.
        split: ``"val"`` (default) or ``"train"``.
        step: the step to read; default the last step logged for ``split``.

    Returns:
        DataFrame ``term, value, weight, weighted, percent`` in log order; ``percent`` sums to
        100 (NaN when the total is zero). A term logged twice at that step keeps its last row.

    Raises:
        ValueError: nothing logged for ``split`` (or at ``step``).
    """
    sub = log[log["split"] == split]
    if sub.empty:
        raise ValueError(f"no rows for split {split!r}")
    step = int(sub["step"].max()) if step is None else int(step)
    sub = sub[(sub["step"] == step) & (sub["term"].str.lower() != "total")]
    sub = sub.drop_duplicates("term", keep="last")
    if sub.empty:
        raise ValueError(f"no rows for split {split!r} at step {step}")
    out = sub[["term", "value", "weight"]].reset_index(drop=True)
    out["weighted"] = out["value"] * out["weight"]
    total = out["weighted"].sum()
    out["percent"] = 100.0 * out["weighted"] / total if total != 0 else np.nan
    out.attrs.update(split=split, step=step)
    return out


def _g(x: float) -> str:
    return "—" if not np.isfinite(x) else f"{x:.3g}"


def loss_table(composition: pd.DataFrame) -> Table:
    """:func:`loss_composition` as a renderable table (values to 3 significant digits, % to 0.1)."""
    header = [Cell(h, latex=latex_escape(h)) for h in ("Term", "Value", "Weight", "Weighted", "%")]
    rows = [
        [
            Cell(str(r.term)),
            Cell(_g(r.value)),
            Cell(_g(r.weight)),
            Cell(_g(r.weighted)),
            Cell("—" if not np.isfinite(r.percent) else f"{r.percent:.1f}"),
        ]
        for r in composition.itertuples(index=False)
    ]
    total = composition["weighted"].sum()
    rows.append(
        [
            Cell("Total", bold=True),
            Cell(""),
            Cell(""),
            Cell(_g(total), bold=True),
            Cell("100.0" if total != 0 else "—", bold=True),
        ]
    )
    split, step = composition.attrs.get("split", "?"), composition.attrs.get("step", "?")
    return Table(
        header=header,
        sections=[(None, rows)],
        align="lcccc",
        caption=f"Loss composition at step {step} ({split}); weighted = weight × value.",
    )
