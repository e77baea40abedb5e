"""Main, ablation and loss tables: cells, bold placement, marks, valid Markdown/LaTeX/CSV."""

import csv
import io
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from mvbench.errors import InputError
from reports.losses import loss_composition, loss_table, read_train_log
from reports.render import to_csv, to_latex, to_markdown
from reports.synthetic import synthetic_per_infant
from reports.tables import ablation_table, main_table, read_published


def md_rows(md: str) -> list[list[str]]:
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    out = []
    for ln in lines:
        assert ln.endswith("|"), ln
        out.append([c.strip() for c in re.split(r"(?<!\\)\|", ln)[1:-1]])
    return out


def assert_valid_markdown(md: str) -> list[list[str]]:
    rows = md_rows(md)
    assert len({len(r) for r in rows}) == 1, "ragged table"
    assert all(re.fullmatch(r":?-{3,}:?", c) for c in rows[1]), "second line is not a separator"
    return rows


def table_df(values: dict[str, dict[str, list[float]]]) -> pd.DataFrame:
    """{model: {metric: per-infant values}} → long per-infant table."""
    rows = []
    for model, by_metric in values.items():
        for metric, vals in by_metric.items():
            rows += [
                {"model": model, "subject": f"s{i:02d}", "metric": metric, "value": v, "n": 9}
                for i, v in enumerate(vals)
            ]
    return pd.DataFrame(rows)


@pytest.fixture
def known():
    """reproj (lower): ours better everywhere; gc10 (higher): base better; pck10_body: ours better
    in median; core11 (lower): tie in printed median."""
    k = np.arange(8.0)
    return table_df(
        {
            "base": {
                "reproj_px": 40 + k,
                "gc10": 0.5 + 0.01 * k,
                "pck10_body": 0.2 + 0.01 * k,
                "pa_mpjpe_core11_mm": 25.0 + 0.2 * k,
            },
            "ours": {
                "reproj_px": 30 + k,
                "gc10": 0.3 + 0.011 * k,
                "pck10_body": 0.4 + 0.011 * k,
                "pa_mpjpe_core11_mm": 25.0 + 0.2 * k + 0.01,
            },
        }
    )


def test_main_table_markdown_bold_and_marks(known):
    md = to_markdown(main_table(known, "base"))
    rows = assert_valid_markdown(md)
    assert rows[0][:3] == ["Metric", "base", "ours"]
    body = {r[0]: r[1:] for r in rows[2:]}
    assert body["*Multi-view consistency*"] == ["", ""]
    # lower is better: ours bold
    assert body["Reprojection (px) ↓"] == ["43.5 ± 2.4", "**33.5 ± 2.4**\\*\\*"]
    # higher is better: base bold; ours significantly *worse* still carries the mark
    assert body["GC@10 px ↑"][0].startswith("**0.54 ± 0.02**")
    assert not body["GC@10 px ↑"][1].startswith("**")
    k = np.arange(8.0)
    nq = 0.7413 * (np.percentile(0.011 * k, 75) - np.percentile(0.011 * k, 25))
    assert body["Body PCK@10 px ↑"][1] == f"**{np.median(0.4 + 0.011 * k):.3f} ({nq:.2f})**\\*\\*"
    # printed tie (25.70 vs 25.71 → 25.7): both bold
    both = body["PA-MPJPE, 11 core joints (mm) ↓"]
    assert all(c.startswith("**25.7 (") for c in both)
    # 8 infants all improving: exact two-sided p = 2/256 < 0.01 → '**'
    assert md.count("\\*\\*") == 4  # reproj, gc10, pck10_body, core11
    assert "Teacher agreement" in md and "GC@5" not in md  # absent metric → no row


def test_main_table_latex_structure_and_compile(known, tmp_path):
    pub = pd.DataFrame(
        {
            "model": ["Sapiens", "Sapiens"],
            "metric": ["reproj_px", "gc10"],
            "value": [22.8, 0.82],
            "spread": [np.nan, 0.05],
        }
    )
    t = main_table(known, "base", published=pub)
    tex = to_latex(t)
    assert tex.startswith(r"\begin{tabular}{@{}lccc@{}}") and r"\toprule" in tex
    assert r"\bottomrule" in tex and r"\midrule" in tex
    for ln in tex.splitlines():
        if ln.endswith(r"\\") and "multicolumn" not in ln:
            assert ln.count("&") == 3, ln
    assert r"\textbf{22.8}" in tex and r"\textbf{0.82 $\pm$ 0.05}" in tex
    assert r"Reprojection (px) $\downarrow$" in tex and r"Sapiens$^\dagger$" in tex
    assert r"33.5 $\pm$ 2.4$^{**}$" in tex and "±" not in tex and "↓" not in tex
    assert "Sapiens" in to_markdown(t) and "—" in to_markdown(t)  # no PCK for Sapiens
    doc = to_latex(t, standalone=True)
    assert doc.startswith(r"\documentclass") and doc.rstrip().endswith(r"\end{document}")
    assert doc.isascii()  # every symbol became a LaTeX command: plain pdflatex needs no unicode
    engine = shutil.which("pdflatex") or shutil.which("tectonic")
    if engine is None:
        pytest.skip("no TeX engine on PATH")
    (tmp_path / "t.tex").write_text(doc)
    args = [engine, "-interaction=nonstopmode", "t.tex"] if "pdflatex" in engine else [engine, "t.tex"]
    res = subprocess.run(args, cwd=tmp_path, capture_output=True, timeout=120)
    assert res.returncode == 0 and (tmp_path / "t.pdf").is_file(), res.stdout[-2000:]


def test_main_table_csv(known):
    t = main_table(known, "base")
    rows = list(csv.reader(io.StringIO(to_csv(t))))
    assert rows[0] == ["group", "Metric", "base", "ours"]
    assert len({len(r) for r in rows}) == 1
    reproj = next(r for r in rows if r[1].startswith("Reprojection"))
    assert reproj == ["Multi-view consistency", "Reprojection (px) ↓", "43.5 ± 2.4", "33.5 ± 2.4**"]


def test_unknown_baseline_raises(known):
    with pytest.raises(InputError, match="baseline 'nope'"):
        main_table(known, "nope")


def test_published_toml_and_csv(tmp_path):
    (tmp_path / "p.toml").write_text(
        '[[published]]\nmodel = "Sapiens"\nmetric = "reproj_px"\nvalue = 22.8\n\n'
        '[[published]]\nmodel = "Sapiens"\nmetric = "gc10"\nvalue = 0.82\nspread = 0.1\n'
    )
    (tmp_path / "p.csv").write_text("model,metric,value\nSapiens,reproj_px,22.8\n")
    t = read_published(tmp_path / "p.toml")
    assert t["value"].tolist() == [22.8, 0.82] and np.isnan(t["spread"][0])
    assert t["spread"][1] == 0.1
    c = read_published(tmp_path / "p.csv")
    assert c.iloc[0].tolist()[:3] == ["Sapiens", "reproj_px", 22.8]
    (tmp_path / "bad.csv").write_text("model,value\nx,1\n")
    with pytest.raises(InputError, match="metric"):
        read_published(tmp_path / "bad.csv")


def test_ablation_table_bold_per_column():
    df = synthetic_per_infant()
    other = synthetic_per_infant(seed=5)
    other = other[other.model == "ours"].assign(model="swept")
    other["value"] = other["value"] * 0.5  # halves every metric: best px/mm, worst PCK/GC
    df = pd.concat([df, other])
    t = ablation_table(
        df, "base", ["ours", "swept"], metrics=["pck10_body", "reproj_px", "gc10", "not_a_metric"]
    )
    rows = assert_valid_markdown(to_markdown(t))
    assert rows[0] == ["Run", "Body PCK@10 px ↑", "Reprojection (px) ↓", "GC@10 px ↑"]
    body = {r[0]: r[1:] for r in rows[2:]}
    assert list(body) == ["base", "ours", "swept"]
    assert body["ours"][0].startswith("**") and not body["swept"][0].startswith("**")
    assert body["swept"][1].startswith("**") and not body["ours"][1].startswith("**")
    assert body["ours"][2].startswith("**")
    assert body["ours"][0].endswith("\\*\\*\\*")  # 11/11 improve: p = 2/2048


LOG_TERMS = [  # a hand-made log (term, value, weight → % of the total 8.0); the table from a real
    # training run's log is tested in tests/test_train.py
    ("kpt_major", 3.0, 1.0, 37.5),
    ("kpt_head", 2.0, 1.0, 25.0),
    ("kpt_body", 4.0, 0.5, 25.0),
    ("kpt_face", 6.0, 0.1, 7.5),
    ("normals", 0.4, 0.5, 2.5),
    ("silhouette", 2.0, 0.1, 2.5),
]


def _log_rows():
    rows = []
    for step in (100, 200):
        for split in ("train", "val"):
            scale = 1.0 if (step == 200 and split == "val") else 3.0
            rows += [
                {"step": step, "split": split, "term": t, "value": v * scale, "weight": w}
                for t, v, w, _ in LOG_TERMS
            ]
            rows.append({"step": step, "split": split, "term": "total", "value": 8.0, "weight": 1})
    return rows


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_loss_composition_of_a_log(tmp_path, fmt):
    path = tmp_path / f"log.{fmt}"
    rows = _log_rows()
    if fmt == "csv":
        pd.DataFrame(rows).to_csv(path, index=False)
    else:
        import json

        path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    comp = loss_composition(read_train_log(path))  # default: val, last step (200)
    assert comp.attrs == {"split": "val", "step": 200}
    assert comp["weighted"].tolist() == pytest.approx([v * w for _, v, w, _ in LOG_TERMS])
    assert comp["percent"].round(1).tolist() == [p for *_, p in LOG_TERMS]
    assert comp["percent"].sum() == pytest.approx(100.0)
    md = to_markdown(loss_table(comp))
    rows_md = assert_valid_markdown(md)
    assert rows_md[2] == ["kpt\\_major", "3", "1", "3", "37.5"]
    assert rows_md[-1][0] == "**Total**" and rows_md[-1][3] == "**8**"
    train = loss_composition(read_train_log(path), split="train", step=100)
    assert train["value"].iloc[0] == pytest.approx(3 * 3.0)


def test_train_log_missing_column(tmp_path):
    (tmp_path / "log.csv").write_text("step,split,term,value\n1,val,a,2\n")
    with pytest.raises(InputError, match="weight"):
        read_train_log(tmp_path / "log.csv")
