"""What each metric id means to a table: its label (with its unit), which way is better, its
format, group and figure axis.

The ids are the evaluate harness's (``per_infant.csv``). A metric id not listed here still renders
(a generic entry is made from its name: ``_px``/``_mm`` suffixes are lower-is-better, anything else
higher-is-better), so a new metric in ``per_infant.csv`` never breaks a report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Direction = Literal["lower", "higher"]
Statistic = Literal["mean_std", "median_niqr"]

MULTIVIEW = "Multi-view consistency"
TEACHER = "Teacher agreement"


@dataclass(frozen=True)
class MetricMeta:
    """How one metric is shown.

    Attributes:
        id: the metric id used in ``per_infant.csv``.
        label: plain-text / Markdown label (unicode allowed).
        latex: LaTeX label (already escaped, math allowed).
        direction: ``"lower"`` or ``"higher"`` is better.
        fmt: format spec for the central value, e.g. ``".3f"``.
        spread_fmt: format spec for the spread (std or nIQR).
        group: the main table's row group, or ``None`` if not in the main table.
        statistic: ``"mean_std"`` (mean ± std) or ``"median_niqr"`` (median (nIQR)).
        axis: a figure axis label for the value, with its unit.
    """

    id: str
    label: str
    latex: str
    direction: Direction
    fmt: str
    spread_fmt: str
    group: str | None
    statistic: Statistic
    axis: str = ""

    @property
    def arrow(self) -> str:
        """``↓`` for lower-is-better, ``↑`` for higher-is-better."""
        return "↓" if self.direction == "lower" else "↑"

    @property
    def latex_arrow(self) -> str:
        return r"$\downarrow$" if self.direction == "lower" else r"$\uparrow$"

    @property
    def lower_is_better(self) -> bool:
        return self.direction == "lower"

    @property
    def teacher_agreement(self) -> bool:
        """Scored against the reference model (same-view PCK, PA-MPJPE): for the model that is the
        reference's own source, an agreement with itself."""
        return self.id.startswith(("pck", "pa_mpjpe"))


def _m(id, label, latex, direction, fmt, spread_fmt, group, statistic, axis) -> MetricMeta:
    return MetricMeta(id, label, latex, direction, fmt, spread_fmt, group, statistic, axis)


def _pck(part: str, r: int, group: str | None) -> MetricMeta:
    label = f"{part.capitalize()} PCK@{r} px"
    return _m(
        f"pck{r}_{part}",
        label,
        label,
        "higher",
        ".3f",
        ".2f",
        group,
        "median_niqr",
        f"fraction within {r} px (of the reference's)",
    )


def _gc(d: int) -> MetricMeta:
    return _m(
        f"gc{d}",
        f"GC@{d} px",
        f"GC@{d} px",
        "higher",
        ".2f",
        ".2f",
        MULTIVIEW,
        "mean_std",
        f"fraction reprojected within {d} px",
    )


METRICS: dict[str, MetricMeta] = {
    m.id: m
    for m in (
        _m(
            "reproj_px",
            "Reprojection (px)",
            "Reprojection (px)",
            "lower",
            ".1f",
            ".1f",
            MULTIVIEW,
            "mean_std",
            "reprojection error, px",
        ),
        _gc(5),
        _gc(10),
        _pck("body", 2, None),
        _pck("body", 5, None),
        _pck("body", 10, TEACHER),
        _pck("face", 2, None),
        _pck("face", 5, None),
        _pck("face", 10, TEACHER),
        _pck("all", 10, None),
        _m(
            "pa_mpjpe_core11_mm",
            "PA-MPJPE, 11 core joints (mm)",
            "PA-MPJPE, 11 core joints (mm)",
            "lower",
            ".1f",
            ".1f",
            TEACHER,
            "median_niqr",
            "PA-MPJPE, mm",
        ),
        _m(
            "pa_mpjpe_core13_mm",
            "PA-MPJPE, + hips (13 kpt) (mm)",
            "PA-MPJPE, $+$ hips (13 kpt) (mm)",
            "lower",
            ".1f",
            ".1f",
            TEACHER,
            "median_niqr",
            "PA-MPJPE, mm",
        ),
        _m(
            "pa_mpjpe_mhr70_mm",
            "PA-MPJPE, MHR-70 (mm)",
            "PA-MPJPE, MHR-70 (mm)",
            "lower",
            ".1f",
            ".1f",
            TEACHER,
            "median_niqr",
            "PA-MPJPE, mm",
        ),
    )
}

#: The main table's rows in order, by group (the paper's Table 1 plus GC@5).
MAIN_ROWS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (MULTIVIEW, ("reproj_px", "gc5", "gc10")),
    (TEACHER, ("pck10_body", "pck10_face", "pa_mpjpe_core11_mm", "pa_mpjpe_core13_mm", "pa_mpjpe_mhr70_mm")),
)

#: Default ablation columns (the paper's Table S1).
ABLATION_METRICS: tuple[str, ...] = (
    "pck10_body",
    "pck10_face",
    "pa_mpjpe_core11_mm",
    "reproj_px",
    "gc10",
    "pa_mpjpe_mhr70_mm",
)


def latex_escape(text: str) -> str:
    """Escape LaTeX's special characters in plain text (model names, free labels).

    The few non-ASCII symbols the reports print (± × · † ↑ ↓ → —) become LaTeX commands, so the
    output compiles with plain pdflatex.
    """
    repl = {
        "\\": r"\textbackslash{}",
        "&": r"\&",
        "%": r"\%",
        "$": r"\$",
        "#": r"\#",
        "_": r"\_",
        "{": r"\{",
        "}": r"\}",
        "~": r"\textasciitilde{}",
        "^": r"\textasciicircum{}",
        "±": r"$\pm$",
        "×": r"$\times$",
        "·": r"$\cdot$",
        "†": r"$^\dagger$",
        "↑": r"$\uparrow$",
        "↓": r"$\downarrow$",
        "→": r"$\rightarrow$",
        "—": "---",
        "<": r"$<$",
        ">": r"$>$",
    }
    return "".join(repl.get(c, c) for c in text)


def metric_meta(metric_id: str) -> MetricMeta:
    """The :class:`MetricMeta` for ``metric_id``; a generic one for ids not in :data:`METRICS`."""
    if metric_id in METRICS:
        return METRICS[metric_id]
    lower = metric_id.endswith(("_px", "_mm"))
    return MetricMeta(
        id=metric_id,
        label=metric_id,
        latex=latex_escape(metric_id),
        direction="lower" if lower else "higher",
        fmt=".3g",
        spread_fmt=".2g",
        group=None,
        statistic="median_niqr",
        axis=f"{metric_id}, {metric_id[-2:]}" if lower else metric_id,
    )
