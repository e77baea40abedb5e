"""``mvbench report`` end to end on synthetic per-infant tables, and its one-line errors."""

import re

import pandas as pd
import pytest

from mvbench.cli import main
from reports.report import write_report
from reports.synthetic import synthetic_per_infant


def _results(tmp_path):
    df = synthetic_per_infant()
    run_a = tmp_path / "runA"
    run_a.mkdir()
    df.to_csv(run_a / "per_infant.csv", index=False)
    other = synthetic_per_infant(seed=7)
    other = pd.concat([df[df.model == "base"], other[other.model == "ours"].assign(model="sweep")])
    run_b = tmp_path / "runB"
    run_b.mkdir()
    other.to_csv(run_b / "per_infant.csv", index=False)
    return run_a, run_b


def test_cli_report_writes_index(tmp_path, capsys):
    run_a, _ = _results(tmp_path)
    out = tmp_path / "rep"
    assert main(["report", str(run_a), "--baseline", "base", "--out", str(out)]) == 0
    index = (out / "index.md").read_text()
    for name in (
        "main.md",
        "main.tex",
        "main_standalone.tex",
        "main.csv",
        "stats.csv",
        "slopes_ours.png",
        "slopes_ours.pdf",
    ):
        assert (out / name).is_file(), name
    assert "![ours vs base](slopes_ours.png)" in index
    for link in re.findall(r"\]\(([^)]+)\)", index):  # every relative link resolves
        assert (out / link).is_file(), link
    assert "Ablation" not in index  # one model vs baseline: no ablation table
    stats = pd.read_csv(out / "stats.csv")
    assert len(stats) == 26 and stats.loc[stats.model == "ours", "p_value"].notna().all()


def test_write_report_several_dirs_published_and_log(tmp_path):
    run_a, run_b = _results(tmp_path)
    (tmp_path / "pub.csv").write_text("model,metric,value\nSapiens,reproj_px,22.8\n")
    log = pd.DataFrame(
        [
            {"step": s, "split": sp, "term": t, "value": v, "weight": w}
            for s in (1, 2)
            for sp in ("train", "val")
            for t, v, w in (("kpt", 2.0, 1.0), ("silh", 1.0, 0.5))
        ]
    )
    log.to_csv(tmp_path / "log.csv", index=False)
    index = write_report(
        [run_a, run_b],
        "base",
        tmp_path / "rep",
        published=tmp_path / "pub.csv",
        train_log=tmp_path / "log.csv",
        metrics=["reproj_px", "gc10"],
    )
    text = index.read_text()
    out = index.parent
    for name in ("ablation.md", "ablation.tex", "ablation.csv", "losses.md", "slopes_sweep.png"):
        assert (out / name).is_file(), name
    assert "Sapiens †" in (out / "main.md").read_text()
    abl = (out / "ablation.md").read_text()
    assert abl.splitlines()[0] == "| Run | Reprojection (px) ↓ | GC@10 px ↑ |"
    assert [ln.split("|")[1].strip() for ln in abl.splitlines()[2:5]] == ["base", "ours", "sweep"]
    assert "| silh | 1 | 0.5 | 0.5 | 20.0 |" in text  # 0.5 of a 2.5 total
    for link in re.findall(r"\]\(([^)]+)\)", text):
        assert (out / link).is_file(), link


def test_cli_missing_per_infant_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code = main(["report", str(tmp_path / "empty"), "--baseline", "base", "--out", str(tmp_path / "rep")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "per_infant.csv" in err and "Traceback" not in err


def test_cli_missing_baseline_is_one_line(tmp_path, capsys):
    run_a, _ = _results(tmp_path)
    code = main(["report", str(run_a), "--baseline", "nope", "--out", str(tmp_path / "rep")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "baseline 'nope'" in err and "base" in err
    assert not (tmp_path / "rep" / "index.md").exists()


def test_cli_unknown_metric_is_one_line(tmp_path, capsys):
    run_a, _ = _results(tmp_path)
    code = main(
        [
            "report",
            str(run_a),
            "--baseline",
            "base",
            "--out",
            str(tmp_path / "rep"),
            "--metrics",
            "gc10,bogus",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "bogus" in err


@pytest.mark.parametrize("bad", ["log", "published"])
def test_cli_missing_optional_files(tmp_path, capsys, bad):
    run_a, _ = _results(tmp_path)
    flag = "--train-log" if bad == "log" else "--published"
    code = main(
        [
            "report",
            str(run_a),
            "--baseline",
            "base",
            "--out",
            str(tmp_path / "rep"),
            flag,
            str(tmp_path / "missing.csv"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "missing.csv" in err


def test_small_cohort_flagged_underpowered_in_index(tmp_path):
    df = synthetic_per_infant(n_infants=4)
    (tmp_path / "r").mkdir()
    df.to_csv(tmp_path / "r" / "per_infant.csv", index=False)
    text = write_report([tmp_path / "r"], "base", tmp_path / "rep").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| ours | ")]
    assert len(rows) == 13 and all("underpowered" in ln and "n=4 < 6" in ln for ln in rows)
    all_improve = [ln for ln in rows if "| 4 | 4 | 0 |" in ln]
    assert all_improve and all("| 0.125 |" in ln for ln in all_improve)  # exact p = 2/2**4
    stats = pd.read_csv(tmp_path / "rep" / "stats.csv")
    assert stats.loc[stats.model == "ours", "underpowered"].all()
