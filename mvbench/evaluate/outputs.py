"""Result tables: per recording, per infant (pooled sums / counts), summary across
infants, a Markdown summary and the problems / coverage lists. All written atomically.

Files in ``DIR``:
- ``per_recording.csv``: model, subject, session, recording, metric, value, n
- ``per_infant.csv``: model, subject, metric, value, n (long form)
- ``summary.csv``: model, metric, median, niqr, mean, std, n_infants
- ``summary.md``: one row per metric, one column per model
- ``problems.csv``: model, subject, session, recording, camera, problem (every gap, with its reason)
- ``coverage.csv``: per model and recording, cameras / frames with output and skipped PA frames
- ``manifest.json``: the set's file names and SHA-256, the models, and the reference's source with the
  models that are that source (written last; see :func:`write_outputs`)
- ``per_camera.csv``: model, subject, session, camera, reproj_px, gc5, gc10, n_gated, n_reprojected
  (the multi-view readouts pooled per camera over a session's recordings: one badly calibrated
  camera stands out)
- ``identity.csv``: model, camera_frames (the subject in view), detected, missed, identity_errors,
  missed_share (of camera_frames), identity_error_share (of detected): how often a model's own
  choice of person would not be the subject (:mod:`mvbench.evaluate.identity`)
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from mvbench import _atomic, _digest
from mvbench.evaluate.identity import IDENTITY_KEYS
from mvbench.evaluate.score import LOWER_IS_BETTER, METRICS, MULTIVIEW_METRICS
from mvbench.metrics.summary import summarize

if TYPE_CHECKING:
    from mvbench.evaluate.harness import Evaluation

PROBLEM_COLUMNS = ["model", "subject", "session", "recording", "camera", "problem"]


def per_recording_sums(ev: Evaluation) -> pd.DataFrame:
    """Long table with ``sum`` and ``n`` (and ``value = sum / n``, NaN when n = 0) per model,
    recording and metric."""
    rows = []
    for o in ev.outcomes:
        for model in ev.models:
            r = o.results.get(model)
            if r is None:
                continue
            for m in METRICS:
                s, n = r.sums.get(m, (0.0, 0))
                rows.append((model, o.subject, o.session, o.recording, m, s, n))
    df = pd.DataFrame(rows, columns=["model", "subject", "session", "recording", "metric", "sum", "n"])
    df["n"] = df["n"].astype(np.int64)
    df["value"] = np.where(df["n"] > 0, df["sum"] / df["n"].where(df["n"] > 0, 1), np.nan)
    return df


def per_infant(per_rec: pd.DataFrame, models: list[str]) -> pd.DataFrame:
    """Pool each infant's recordings: value = Σ sum / Σ n (NaN, n = 0 when nothing was scored)."""
    g = per_rec.groupby(["model", "subject", "metric"], sort=False, as_index=False)[["sum", "n"]].sum()
    g["value"] = np.where(g["n"] > 0, g["sum"] / g["n"].where(g["n"] > 0, 1), np.nan)
    g["model"] = pd.Categorical(g["model"], categories=models, ordered=True)
    g["metric"] = pd.Categorical(g["metric"], categories=list(METRICS), ordered=True)
    g = g.sort_values(["model", "subject", "metric"]).reset_index(drop=True)
    g["model"] = g["model"].astype(str)
    g["metric"] = g["metric"].astype(str)
    return g[["model", "subject", "metric", "value", "n"]]


def summary_table(per_inf: pd.DataFrame, models: list[str]) -> pd.DataFrame:
    """Median, nIQR, mean, sample std and count of finite per-infant values for every model and
    metric (:func:`mvbench.metrics.summarize`; NaN and ``n_infants = 0`` where nothing was scored)."""
    rows = []
    for model in models:
        sub = per_inf[per_inf["model"] == model]
        for m in METRICS:
            s = summarize(sub.loc[sub["metric"] == m, "value"].to_numpy())
            rows.append(
                dict(
                    model=model, metric=m, median=s.median, niqr=s.niqr, mean=s.mean, std=s.std, n_infants=s.n
                )
            )
    return pd.DataFrame(rows, columns=["model", "metric", "median", "niqr", "mean", "std", "n_infants"])


def summary_markdown(summary: pd.DataFrame, models: list[str]) -> str:
    """Rows = metrics, columns = models; ``mean ± std`` for multi-view rows, ``median (nIQR)`` for
    teacher-agreement rows; a unique best per row in bold; ``—`` where a model has no value."""
    lines = ["| metric | " + " | ".join(models) + " |", "| --- |" + " --- |" * len(models)]
    for m in METRICS:
        sub = summary[summary["metric"] == m].set_index("model")
        centre = "mean" if m in MULTIVIEW_METRICS else "median"
        fmt = ".3f" if m.startswith(("gc", "pck")) else ".2f"
        shown = {k: float(format(sub.loc[k, centre], fmt)) for k in models if np.isfinite(sub.loc[k, centre])}
        best = None
        if len(shown) > 1:  # bold only a unique best, as displayed
            top = (min if m in LOWER_IS_BETTER else max)(shown.values())
            winners = [k for k, v in shown.items() if v == top]
            best = winners[0] if len(winners) == 1 else None
        cells = []
        for k in models:
            row = sub.loc[k]
            if not np.isfinite(row[centre]):
                cells.append("—")
                continue
            spread = row["std"] if centre == "mean" else row["niqr"]
            sp = "—" if not np.isfinite(spread) else format(spread, fmt)
            text = f"{row[centre]:{fmt}} ± {sp}" if centre == "mean" else f"{row[centre]:{fmt}} ({sp})"
            cells.append(f"**{text}**" if k == best else text)
        arrow = "↓" if m in LOWER_IS_BETTER else "↑"
        lines.append(f"| {m} {arrow} | " + " | ".join(cells) + " |")
    n = summary.groupby("model")["n_infants"].max()
    foot = ", ".join(f"{k}: {int(n.get(k, 0))}" for k in models)
    return (
        "# Evaluation summary\n\nMulti-view rows (reproj_px, gc5, gc10): mean ± std over infants; "
        "other rows: median (nIQR) over infants.\n\n" + "\n".join(lines) + f"\n\nInfants scored: {foot}\n"
    )


def coverage_table(ev: Evaluation) -> pd.DataFrame:
    """Per model and recording: cameras and frames with output, failed triangulations, skipped PA frames."""
    cols = [
        "cameras",
        "cameras_with_output",
        "frames",
        "frames_with_reference",
        "tri_failed",
        "pa_skipped_core11",
        "pa_skipped_core13",
        "pa_skipped_mhr70",
        *IDENTITY_KEYS,
    ]
    rows = []
    for o in ev.outcomes:
        for model in ev.models:
            r = o.results.get(model)
            if r is not None:
                rows.append(
                    dict(
                        model=model,
                        subject=o.subject,
                        session=o.session,
                        recording=o.recording,
                        **{c: r.extra.get(c, 0) for c in cols},
                    )
                )
    return pd.DataFrame(rows, columns=["model", "subject", "session", "recording"] + cols)


IDENTITY_COLUMNS = [
    "model",
    "camera_frames",
    "detected",
    "missed",
    "identity_errors",
    "missed_share",
    "identity_error_share",
    "several_people",
]


def identity_table(ev: Evaluation) -> pd.DataFrame:
    """Per model, pooled over the scored recordings: camera-frames with the subject in view, those
    where the model detected someone, missed the subject, or ranked another person first."""
    rows = []
    for model in ev.models:
        tot = dict.fromkeys(IDENTITY_KEYS, 0)
        for o in ev.outcomes:
            r = o.results.get(model)
            if r is not None:
                for k in IDENTITY_KEYS:
                    tot[k] += int(r.extra.get(k, 0))
        n, det = tot["identity_in_view"], tot["identity_detected"]
        rows.append(
            dict(
                model=model,
                camera_frames=n,
                detected=det,
                missed=tot["identity_missed"],
                identity_errors=tot["identity_errors"],
                missed_share=tot["identity_missed"] / n if n else np.nan,
                identity_error_share=tot["identity_errors"] / det if det else np.nan,
                several_people=tot["identity_several"] > 0,
            )
        )
    return pd.DataFrame(rows, columns=IDENTITY_COLUMNS)


def identity_markdown(table: pd.DataFrame) -> str:
    """The identity lines of ``summary.md`` (empty unless some file, the reference's or a model's,
    held several people)."""
    lines = []
    if not table["several_people"].any():
        return ""
    for _, r in table.iterrows():
        if not r["camera_frames"]:
            continue
        err = "—" if not np.isfinite(r["identity_error_share"]) else f"{r['identity_error_share']:.1%}"
        lines.append(
            f"- {r['model']}: best-scoring person not the subject in {err} of {int(r['detected']):,} "
            f"camera-frames with a detection; subject missed in {r['missed_share']:.1%} of "
            f"{int(r['camera_frames']):,} with the subject in view"
        )
    return ("\n\nIdentity (several people per camera):\n\n" + "\n".join(lines) + "\n") if lines else ""


STAGING = ".tables.partial"  # + ".<pid>": each run's new set is written there in full before any table in DIR is replaced
PARTIAL_DIR = "partial"  # the tables of an evaluate that refused some input (exit 2), beside DIR's own
COMPLETE = "COMPLETE"
MANIFEST = "manifest.json"


PER_CAMERA_COLUMNS = [
    "model",
    "subject",
    "session",
    "camera",
    "reproj_px",
    "gc5",
    "gc10",
    "n_gated",
    "n_reprojected",
]


def per_camera_table(ev: Evaluation) -> pd.DataFrame:
    """Reprojection error (mean over gated detections with a 3D point), GC_5, GC_10 (over gated
    detections) and the counts, per model × session × camera, pooled over the session's recordings."""
    rows = []
    for model in ev.models:
        for o in ev.outcomes:
            r = o.results.get(model)
            pc = None if r is None else r.extra.get("per_camera")
            if not pc:
                continue
            for c, cam in enumerate(r.extra.get("camera_names", [])):
                rows.append(
                    (
                        model,
                        o.subject,
                        o.session,
                        cam,
                        pc["reproj_sum_px"][c],
                        pc["reprojected"][c],
                        pc["gc5_hits"][c],
                        pc["gc10_hits"][c],
                        pc["gated"][c],
                    )
                )
    cols = ["model", "subject", "session", "camera", "s", "nr", "h5", "h10", "ng"]
    df = pd.DataFrame(rows, columns=cols)
    g = df.groupby(["model", "subject", "session", "camera"], sort=False, as_index=False)[
        ["s", "nr", "h5", "h10", "ng"]
    ].sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        g["reproj_px"] = np.where(g["nr"] > 0, g["s"] / g["nr"].where(g["nr"] > 0, 1), np.nan)
        g["gc5"] = np.where(g["ng"] > 0, g["h5"] / g["ng"].where(g["ng"] > 0, 1), np.nan)
        g["gc10"] = np.where(g["ng"] > 0, g["h10"] / g["ng"].where(g["ng"] > 0, 1), np.nan)
    g["n_gated"] = g["ng"].astype(np.int64)
    g["n_reprojected"] = g["nr"].astype(np.int64)
    return g[PER_CAMERA_COLUMNS]


def write_outputs(out_dir: str | Path, ev: Evaluation) -> dict[str, pd.DataFrame]:
    """Write every table to ``out_dir`` as one set; returns them by file stem.

    The set is first written in full into this run's own ``out_dir/.tables.partial.<pid>/`` with
    ``manifest.json`` (file names and SHA-256), then marked complete, then moved into ``out_dir``
    file by file (manifest last). An interruption before the mark leaves the old tables untouched
    (the partial folder is discarded next time); one after it is finished by :func:`recover_outputs`,
    which the next evaluate or report runs first. Either way ``out_dir`` never holds a mix of two
    runs' tables once recovered. (``mvbench evaluate`` also holds ``out_dir``'s writer lock,
    :mod:`mvbench._lock`, so two runs never write one folder at once.)
    """
    out_dir = Path(out_dir)
    per_rec = per_recording_sums(ev)
    per_inf = per_infant(per_rec, ev.models)
    summ = summary_table(per_inf, ev.models)
    per_rec = per_rec.assign(reference=getattr(ev, "reference_method", ""))
    tables = dict(
        per_recording=per_rec[
            ["model", "subject", "session", "recording", "metric", "value", "n", "reference"]
        ],
        per_infant=per_inf,
        summary=summ,
        problems=pd.DataFrame(ev.problems, columns=PROBLEM_COLUMNS),
        coverage=coverage_table(ev),
        per_camera=per_camera_table(ev),
        identity=identity_table(ev),
    )
    texts = {f"{name}.csv": df.to_csv(index=False) for name, df in tables.items()}
    texts["summary.md"] = summary_markdown(summ, ev.models)
    if getattr(ev, "reference_method", ""):
        texts["summary.md"] = texts["summary.md"].rstrip("\n") + f"\n\n3D reference: {ev.reference_method}.\n"
    texts["summary.md"] += identity_markdown(tables["identity"])
    recover_outputs(out_dir)
    stage = out_dir / f"{STAGING}.{os.getpid()}"
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    for name, text in texts.items():
        _atomic.write_text(stage / name, text)
    manifest = dict(
        files={n: _digest.key(t) for n, t in texts.items()},
        models=list(ev.models),
        # the reference's source, and the models that are it (their teacher agreement is with themselves)
        reference=dict(
            source=getattr(ev, "reference_source", ""), models=list(getattr(ev, "reference_models", []))
        ),
    )
    _atomic.write_text(stage / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    _atomic.write_text(stage / COMPLETE, "")
    _finish(stage, out_dir)
    return tables


def _stages(out_dir: Path) -> list[tuple[Path, int | None]]:
    """The staging folders in ``out_dir`` with their writer's pid (None: a folder of the older,
    pid-less name), oldest first."""
    found = []
    try:
        entries = list(out_dir.iterdir())
    except OSError:
        return []
    for p in entries:
        if p.name == STAGING:
            found.append((p, None))
        elif p.name.startswith(STAGING + ".") and p.name[len(STAGING) + 1 :].isdigit() and p.is_dir():
            found.append((p, int(p.name[len(STAGING) + 1 :])))

    def mtime(stage: Path) -> int:
        try:
            return stage.stat().st_mtime_ns
        except OSError:
            return 0

    return sorted(found, key=lambda sp: mtime(sp[0]))


def _finish(stage: Path, out_dir: Path) -> None:
    """Move a complete set's tables into ``out_dir`` (manifest last), or discard an incomplete one."""
    if (stage / COMPLETE).is_file():
        names = sorted(
            p.name
            for p in stage.iterdir()
            if p.name not in (COMPLETE, MANIFEST) and not p.name.startswith(".")
        )
        for name in names + ([MANIFEST] if (stage / MANIFEST).is_file() else []):
            _atomic.move(stage / name, Path(out_dir) / name)
    shutil.rmtree(stage)


def recover_outputs(out_dir: str | Path) -> None:
    """Finish (if it was complete) or discard (if not) each table set left in ``out_dir`` by an
    interrupted :func:`write_outputs` whose process is gone; a set still being written by a live
    process (another run, seen by ``mvbench report``) is left to it."""
    out_dir = Path(out_dir)
    for stage, pid in _stages(out_dir):
        if pid is None or not _atomic.process_alive(pid):
            _finish(stage, out_dir)


def read_manifest(out_dir: str | Path) -> dict | None:
    """``manifest.json`` of a results folder (``None`` for a folder written before manifests)."""
    path = Path(out_dir) / MANIFEST
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
