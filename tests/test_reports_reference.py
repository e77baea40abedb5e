"""The report and the 3D reference: the caption names it and its settings; the model that is its own
source is shown as the reference, never ranked or tested."""

import re

import numpy as np
import pandas as pd

from mvbench.triangulation import describe_method
from reports.report import write_report
from reports.synthetic import synthetic_per_infant


def test_caption_names_the_reference_and_its_settings(tmp_path):
    df = synthetic_per_infant()
    ref = describe_method()
    for name, refs in (("with", [ref, ref]), ("without", None)):
        d = tmp_path / name
        d.mkdir()
        df.to_csv(d / "per_infant.csv", index=False)
        if refs:
            pd.DataFrame(
                {
                    "model": ["base", "ours"],
                    "subject": "s1",
                    "session": "a",
                    "recording": "r",
                    "metric": "mpjpe",
                    "value": [1.0, 2.0],
                    "n": 1,
                    "reference": refs,
                }
            ).to_csv(d / "per_recording.csv", index=False)
        write_report([d], "base", tmp_path / f"rep_{name}")
    main_with = (tmp_path / "rep_with" / "main.md").read_text()
    assert f"3D reference: {ref}." in main_with and main_with.count("3D reference") == 1
    assert "σ 150 mm, gate 0.5, homogeneous DLT" in main_with
    assert "3D reference" in (tmp_path / "rep_with" / "main_standalone.tex").read_text()
    assert "3D reference" not in (tmp_path / "rep_without" / "main.md").read_text()


# ---- the model that is the reference's own source: self-agreement is not a result ---------------------


def _with_reference_model(n_infants=11):
    """base and ours from the synthetic table, plus "sapiens": the reference's own source, so its
    same-view PCK is exactly 1 and its multi-view rows are the best of the three."""
    df = synthetic_per_infant(n_infants=n_infants)
    sap = df[df.model == "base"].assign(model="sapiens")
    teacher = sap.metric.str.startswith("pck")
    sap.loc[teacher, "value"] = 1.0
    sap.loc[sap.metric.str.startswith("pa_mpjpe"), "value"] = float("nan")  # no 3D keypoints
    sap.loc[sap.metric == "reproj_px", "value"] = 5.0 + 0.1 * np.arange(n_infants)
    return pd.concat([df, sap], ignore_index=True)


def _cells(md):
    """``{row label: {column: cell}}`` of a Markdown table."""
    rows = [
        [c.strip() for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in md.splitlines() if ln.startswith("|")
    ]
    return {r[0]: dict(zip(rows[0][1:], r[1:])) for r in rows[2:]}


def test_reference_model_cells_say_reference_not_bold_not_starred():
    from reports.render import to_latex, to_markdown
    from reports.tables import ablation_table, main_table

    df = _with_reference_model()
    plain = _cells(to_markdown(main_table(df, "base", ["ours", "sapiens"])))
    assert (
        plain["Body PCK@10 px ↑"]["sapiens"].startswith("**1.000")
        and "\\*" in plain["Body PCK@10 px ↑"]["sapiens"]
    )
    table = main_table(df, "base", ["ours", "sapiens"], reference_models=["sapiens"])
    cells = _cells(to_markdown(table))
    for row in ("Body PCK@10 px ↑", "Face PCK@10 px ↑"):
        assert cells[row]["sapiens"] == "reference"  # no bold, no mark
        assert cells[row]["ours"].startswith("**") and cells[row]["ours"].endswith(
            "\\*\\*\\*"
        )  # ours is the best
    assert cells["Reprojection (px) ↓"]["sapiens"].startswith("**5.5 ± 0.3**")  # multi-view: a score like any
    assert "sapiens: the 3D reference's own source" in table.caption
    assert r"\textit{reference}" in to_latex(table) and r"\textbf{1.000" not in to_latex(table)
    abl = _cells(
        to_markdown(
            ablation_table(
                df,
                "base",
                ["ours", "sapiens"],
                metrics=["pck10_body", "reproj_px"],
                reference_models=["sapiens"],
            )
        )
    )
    assert abl["sapiens"]["Body PCK@10 px ↑"] == "reference" and abl["ours"]["Body PCK@10 px ↑"].startswith(
        "**"
    )
    # the reference's source as the baseline: no teacher-agreement row is tested against it
    vs_ref = _cells(to_markdown(main_table(df, "sapiens", ["base", "ours"], reference_models=["sapiens"])))
    assert "\\*" not in vs_ref["Body PCK@10 px ↑"]["ours"] and "\\*" in vs_ref["Reprojection (px) ↓"]["ours"]


def test_report_from_a_real_evaluation_knows_its_reference_model(small_cohort, tmp_path):
    """evaluate records which models are the reference's source (manifest.json); the report shows
    them as the reference, draws no slope plot for them and tests nothing against a self-agreement."""
    from mvbench.evaluate import run_evaluation

    ev_dir = tmp_path / "eval"
    ev = run_evaluation(
        small_cohort.path,
        ["teacher=keypoints:sapiens", "keypoints:sam3d-sim"],
        ev_dir,
        progress=False,
        warn=lambda _line: None,
    )
    assert ev.reference_models == ["teacher"]
    index = write_report([ev_dir], "sam3d-sim", tmp_path / "rep")
    main = _cells((tmp_path / "rep" / "main.md").read_text())
    assert main["Body PCK@10 px ↑"]["teacher"] == "reference"
    assert main["Reprojection (px) ↓"]["teacher"] not in ("reference", "—")
    assert not (tmp_path / "rep" / "slopes_teacher.png").exists()
    text = index.read_text()
    assert "*teacher: no slope plot (the 3D reference's own source" in text and "2 infants" in text
    stats = pd.read_csv(tmp_path / "rep" / "stats.csv")
    self_rows = stats[(stats.model == "teacher") & stats.metric.str.startswith("pck")]
    assert len(self_rows) and self_rows.p_value.isna().all() and (self_rows.note.str.contains("itself")).all()
    assert stats[(stats.model == "teacher") & (stats.metric == "reproj_px")].p_value.notna().all()
    # told on the command line instead (results without a manifest): the same table
    (ev_dir / "manifest.json").unlink()
    write_report([ev_dir], "sam3d-sim", tmp_path / "rep2", reference_models=["teacher"])
    assert (tmp_path / "rep2" / "main.md").read_text() == (tmp_path / "rep" / "main.md").read_text()


def test_counts_are_grammatical(tmp_path):
    df = synthetic_per_infant(n_infants=1)
    (tmp_path / "r").mkdir()
    df.to_csv(tmp_path / "r" / "per_infant.csv", index=False)
    text = write_report([tmp_path / "r"], "base", tmp_path / "rep").read_text()
    assert "· 1 infant ·" in text and "1 infants" not in text
