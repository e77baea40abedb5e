"""Reading the evaluate harness's ``per_infant.csv`` from one or several results directories.

Input: ``RESULTS_DIR/per_infant.csv`` as ``mvbench evaluate`` writes it, long form, columns
``model, subject, metric, value, n``; ``value`` may be NaN (that infant is missing for that metric).
Its ``manifest.json``, when there is one, names the models that are the 3D reference's own source.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from mvbench.errors import InputError

COLUMNS = ("model", "subject", "metric", "value", "n")
FILENAME = "per_infant.csv"


def per_infant_path(results: str | os.PathLike) -> Path:
    """``results/per_infant.csv``, or ``results`` itself when it is a CSV file."""
    p = Path(results)
    return p if p.is_file() and p.suffix == ".csv" else p / FILENAME


def read_per_infant(results: str | os.PathLike) -> pd.DataFrame:
    """Read and check one ``per_infant.csv``.

    Args:
        results: a results directory (or the CSV file itself).

    Returns:
        DataFrame with columns ``model, subject, metric`` (str), ``value`` (float, NaN = missing),
        ``n`` (float; NaN where the file leaves it empty).

    Raises:
        InputError: file missing or unreadable, columns missing, non-numeric or infinite values, or
            one (model, subject, metric) given twice with different values.
    """
    path = per_infant_path(results)
    if Path(results).is_dir():  # finish or discard a table set an interrupted evaluate left
        from mvbench.evaluate.outputs import recover_outputs

        recover_outputs(results)
    if not path.is_file():
        from mvbench.evaluate.outputs import PARTIAL_DIR

        if (path.parent / PARTIAL_DIR / FILENAME).is_file():  # a run that refused some input wrote only those
            raise InputError(
                path,
                f"not found: {path.parent / PARTIAL_DIR} holds the tables of an evaluate that "
                f"refused some input (its problems.csv says which); fix them, or accept those "
                f"tables with evaluate --allow-unusable",
            )
        raise InputError(path, "not found (run `mvbench evaluate ... --out DIR` first)")
    try:
        df = pd.read_csv(path, dtype={"model": str, "subject": str, "metric": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not a readable CSV ({type(exc).__name__})") from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise InputError(path, f"missing column(s) {', '.join(missing)}; need {', '.join(COLUMNS)}")
    df = df[list(COLUMNS)].copy()
    for col in ("value", "n"):
        num = pd.to_numeric(df[col], errors="coerce")
        bad = num.isna() & df[col].notna() & (df[col].astype(str).str.lower() != "nan")
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0]) + 2
            raise InputError(path, f"line {row}: {col}={df[col].iloc[row - 2]!r} is not a number")
        df[col] = num.astype(float)
    refuse_infinite(df, ("value", "n"), path)
    if df[["model", "subject", "metric"]].isna().any().any():
        raise InputError(path, "empty model, subject or metric")
    df = _dedupe(df, path)
    return df.reset_index(drop=True)


def refuse_infinite(
    df: pd.DataFrame,
    columns: Sequence[str],
    path: Path,
    lines: Sequence[int] | None = None,
    what: str = "line",
) -> None:
    """:class:`InputError` naming the file and the line (``lines[i]`` for row ``i``; default: a CSV's
    ``i + 2``, after its header) of the first ±inf in ``columns`` (NaN stays: a missing value)."""
    for col in columns:
        values = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = np.isinf(values)
        if bad.any():
            i = int(np.argmax(bad))
            where = lines[i] if lines is not None else i + 2
            raise InputError(
                path,
                f"{what} {where}: {col} = {values[i]:g} is not a finite number (write NaN or "
                f"leave the cell empty for a missing value)",
            )


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.isclose(a, b, rtol=1e-12, atol=0.0, equal_nan=True)


def _dedupe(df: pd.DataFrame, path: Path) -> pd.DataFrame:
    """Drop repeated (model, subject, metric) rows that agree; raise if they disagree."""
    key = ["model", "subject", "metric"]
    first = df.groupby(key, sort=False)["value"].transform("first").to_numpy(float)
    if not _same(df["value"].to_numpy(float), first).all():
        dup = df[~_same(df["value"].to_numpy(float), first)].iloc[0]
        raise InputError(path, f"{dup['model']}/{dup['subject']}/{dup['metric']} has two values")
    return df.drop_duplicates(subset=key, keep="first")


def load_results(results_dirs: Sequence[str | os.PathLike]) -> pd.DataFrame:
    """Read several results directories into one long table.

    A model that appears in several directories with the same values (e.g. the baseline, scored
    in every run) is kept once. A model name whose values differ between directories is renamed
    ``<dirname>/<model>`` in every directory that has it, so the two are reported separately.

    Returns:
        DataFrame with the :data:`COLUMNS` plus ``source`` (the directory the row came from).
    """
    if not results_dirs:
        raise InputError(None, "no results directory given")
    frames = []
    for d in results_dirs:
        df = read_per_infant(d)
        p = per_infant_path(d).resolve()
        df["source"] = p.parent.name if p.name == FILENAME else p.stem
        frames.append(df)
    allrows = pd.concat(frames, ignore_index=True)
    key = ["model", "subject", "metric"]
    vals = allrows["value"].to_numpy(float)
    first = allrows.groupby(key, sort=False)["value"].transform("first").to_numpy(float)
    conflicted = set(allrows.loc[~_same(vals, first), "model"])
    if conflicted:
        renamed = allrows["source"].astype(str) + "/" + allrows["model"]
        allrows["model"] = np.where(allrows["model"].isin(conflicted), renamed, allrows["model"])
        vals = allrows["value"].to_numpy(float)
        first = allrows.groupby(key, sort=False)["value"].transform("first").to_numpy(float)
        if not _same(vals, first).all():  # two directories with the same basename
            raise InputError(
                None,
                f"model(s) {', '.join(sorted(conflicted))} differ between "
                "directories that share a name; rename the directories",
            )
    return allrows.drop_duplicates(subset=key, keep="first").reset_index(drop=True)


def reference_methods(results_dirs: Sequence[str | os.PathLike]) -> list[str]:
    """The 3D reference methods the results were evaluated against, in order of appearance: the
    ``reference`` column of each directory's ``per_recording.csv`` (the line naming the
    triangulation method and its settings); empty when no directory records one (older results,
    or a bare ``per_infant.csv``)."""
    found: list[str] = []
    for d in results_dirs:
        path = Path(d) / "per_recording.csv"
        if not Path(d).is_dir() or not path.is_file():
            continue
        try:
            col = pd.read_csv(path, usecols=["reference"], dtype={"reference": str})["reference"]
        except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError):
            continue  # no such column: results written before the reference was recorded
        found += [v for v in col.dropna().unique() if v and v not in found]
    return found


def reference_models(results_dirs: Sequence[str | os.PathLike]) -> list[str]:
    """The models that are the 3D reference's own source (evaluate's ``keypoints:<reference>``), from
    each directory's ``manifest.json``, in order of appearance; empty when no manifest says (results
    written before it recorded them, or a bare ``per_infant.csv``)."""
    from mvbench.evaluate.outputs import read_manifest

    found: list[str] = []
    for d in results_dirs:
        if not Path(d).is_dir():
            continue
        try:
            manifest = read_manifest(d) or {}
        except (ValueError, OSError):  # an unreadable manifest: the tables themselves are checked elsewhere
            continue
        found += [m for m in (manifest.get("reference") or {}).get("models", []) if m not in found]
    return found
