"""A small table model and its three renderings: Markdown, LaTeX (booktabs) and CSV.

The table builders (:mod:`reports.tables`, :mod:`reports.losses`) decide *what* a cell says, which
cell is bold and which carries a significance mark; this module only decides how that looks.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field

from reports.metrics_meta import latex_escape


@dataclass
class Cell:
    """One table cell.

    Attributes:
        text: plain text (unicode allowed, e.g. ``±``, ``↓``), used by Markdown and CSV.
        latex: the LaTeX form; ``None`` → ``text`` with LaTeX specials escaped.
        bold: render in bold (best in its row/column).
        mark: significance mark appended after the cell (``*``, ``**``, ``***``), never bold.
    """

    text: str
    latex: str | None = None
    bold: bool = False
    mark: str = ""


@dataclass
class Table:
    """Header cells, then sections of rows, each section with an optional italic group label.

    Every row has exactly ``len(header)`` cells.
    """

    header: list[Cell]
    sections: list[tuple[str | None, list[list[Cell]]]] = field(default_factory=list)
    caption: str = ""
    align: str | None = None  # LaTeX column spec without @{}; default "l" + "c" * (k − 1)

    @property
    def n_cols(self) -> int:
        return len(self.header)

    def rows(self) -> list[list[Cell]]:
        return [r for _, rows in self.sections for r in rows]


def _md_escape(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", r"\|").replace("*", r"\*").replace("_", r"\_")


def _md_cell(c: Cell) -> str:
    body = _md_escape(c.text)
    if c.bold and body:
        body = f"**{body}**"
    return body + _md_escape(c.mark)


def to_markdown(table: Table) -> str:
    """GitHub-flavoured Markdown: header, separator, one line per row; group labels in italics."""
    k = table.n_cols
    lines = [
        "| " + " | ".join(_md_cell(c) for c in table.header) + " |",
        "| " + " | ".join([":---"] + [":---:"] * (k - 1)) + " |",
    ]
    for group, rows in table.sections:
        if group:
            lines.append("| " + " | ".join([f"*{_md_escape(group)}*"] + [""] * (k - 1)) + " |")
        for row in rows:
            _check(row, k)
            lines.append("| " + " | ".join(_md_cell(c) for c in row) + " |")
    out = "\n".join(lines) + "\n"
    if table.caption:
        out += f"\n{table.caption}\n"
    return out


def _tex_cell(c: Cell) -> str:
    body = c.latex if c.latex is not None else latex_escape(c.text)
    if c.bold and body:
        body = rf"\textbf{{{body}}}"
    if c.mark:
        body += rf"$^{{{c.mark}}}$"
    return body


def to_latex(table: Table, standalone: bool = False) -> str:
    """A booktabs ``tabular``; ``standalone=True`` wraps it in a compilable ``article`` document.

    The fragment needs ``\\usepackage{booktabs}`` in the including document.
    """
    k = table.n_cols
    align = table.align or ("l" + "c" * (k - 1))
    lines = [
        rf"\begin{{tabular}}{{@{{}}{align}@{{}}}}",
        r"\toprule",
        " & ".join(_tex_cell(c) for c in table.header) + r" \\",
        r"\midrule",
    ]
    for i, (group, rows) in enumerate(table.sections):
        if i > 0:
            lines.append(r"\addlinespace[2pt]")
        if group:
            lines.append(rf"\multicolumn{{{k}}}{{@{{}}l}}{{\textit{{{latex_escape(group)}}}}} \\")
        for row in rows:
            _check(row, k)
            lines.append(" & ".join(_tex_cell(c) for c in row) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    body = "\n".join(lines) + "\n"
    if not standalone:
        return body
    caption = latex_escape(table.caption)
    return "\n".join(
        [
            r"\documentclass{article}",
            r"\usepackage[T1]{fontenc}",
            r"\usepackage{booktabs}",
            r"\pagestyle{empty}",
            r"\begin{document}",
            r"\begin{table}[h]",
            r"\centering",
            rf"\caption{{{caption}}}" if caption else "",
            r"{\scriptsize",
            r"\setlength{\tabcolsep}{3pt}",
            body.rstrip("\n"),
            r"}",
            r"\end{table}",
            r"\end{document}",
            "",
        ]
    )


def to_csv(table: Table) -> str:
    """CSV: a ``group`` column, then the header's columns; cell text with its mark, no bold."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["group"] + [c.text for c in table.header])
    for group, rows in table.sections:
        for row in rows:
            _check(row, table.n_cols)
            w.writerow([group or ""] + [c.text + c.mark for c in row])
    return buf.getvalue()


def _check(row: list[Cell], k: int) -> None:
    if len(row) != k:
        raise ValueError(f"table row has {len(row)} cells, header has {k}")
