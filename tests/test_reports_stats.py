"""reports.stats against numpy/scipy computed independently; reports.results merging rules."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from mvbench.errors import InputError
from reports.results import load_results, read_per_infant
from reports.stats import (
    comparison_table,
    paired_wilcoxon,
    significance_mark,
    stats_table,
    summarize,
    summary_table,
)
from reports.synthetic import synthetic_per_infant


def test_summarize_matches_numpy_scipy():
    rng = np.random.default_rng(1)
    v = rng.gamma(3.0, 2.0, 11)
    withnan = np.r_[v[:4], np.nan, v[4:], np.nan]
    s = summarize(withnan)
    assert s.n == 11
    assert s.median == pytest.approx(np.median(v), rel=1e-12)
    assert s.niqr == pytest.approx(0.7413 * sps.iqr(v), rel=1e-12)  # scipy: linear by default
    assert s.mean == pytest.approx(v.mean(), rel=1e-12)
    assert s.std == pytest.approx(np.sqrt(np.sum((v - v.mean()) ** 2) / 10), rel=1e-12)
    assert s.sem == pytest.approx(sps.sem(v), rel=1e-12)


def test_summarize_small_n():
    one = summarize(np.array([3.0, np.nan]))
    assert one.n == 1 and one.median == 3.0 and one.niqr == 0.0 and np.isnan(one.std)
    empty = summarize(np.array([np.nan]))
    assert empty.n == 0 and np.isnan(empty.median) and np.isnan(empty.mean)


def test_summary_table_per_model_metric():
    df = synthetic_per_infant()
    df.loc[(df.model == "ours") & (df.metric == "gc10") & (df.subject == "s05"), "value"] = np.nan
    tab = summary_table(df).set_index(["model", "metric"])
    assert len(tab) == 2 * 13
    for (model, metric), g in df.groupby(["model", "metric"]):
        v = g["value"].dropna().to_numpy()
        row = tab.loc[(model, metric)]
        assert row["n"] == len(v)
        assert row["median"] == pytest.approx(np.median(v))
        assert row["niqr"] == pytest.approx(0.7413 * (np.percentile(v, 75) - np.percentile(v, 25)))
        assert row["std"] == pytest.approx(np.std(v, ddof=1))
    assert tab.loc[("ours", "gc10"), "n"] == 10


def test_wilcoxon_p_equals_scipy_and_counts_direction_aware():
    df = synthetic_per_infant()  # reproj_px: infants 2 and 6 regress; gc10 all improve
    comp = comparison_table(df, "base").set_index("metric")
    for metric in ("reproj_px", "gc10", "pck10_body", "pa_mpjpe_core11_mm"):
        b = df[(df.model == "base") & (df.metric == metric)].set_index("subject")["value"]
        o = df[(df.model == "ours") & (df.metric == metric)].set_index("subject")["value"]
        assert comp.loc[metric, "p_value"] == pytest.approx(sps.wilcoxon(o, b[o.index]).pvalue, rel=1e-12)
    assert comp.loc["reproj_px", ["improved", "regressed"]].tolist() == [9, 2]
    assert comp.loc["gc10", ["improved", "regressed"]].tolist() == [11, 0]
    assert comp.loc["pa_mpjpe_core11_mm", ["improved", "regressed"]].tolist() == [10, 1]
    assert comp.loc["gc10", "p_value"] == pytest.approx(2 / 2**11)  # exact: all same sign
    assert not comp["underpowered"].any()


def test_pairs_matched_by_subject_not_row_order():
    df = synthetic_per_infant()
    shuffled = df.sample(frac=1.0, random_state=3)
    drop = (shuffled.model == "base") & (shuffled.subject == "s03")
    shuffled = shuffled[~drop]  # s03 has no baseline → left out of every pair
    comp = comparison_table(shuffled, "base").set_index("metric")
    m = "pck10_face"
    b = df[(df.model == "base") & (df.metric == m) & (df.subject != "s03")].sort_values("subject")
    o = df[(df.model == "ours") & (df.metric == m) & (df.subject != "s03")].sort_values("subject")
    assert comp.loc[m, "n_paired"] == 10
    assert comp.loc[m, "p_value"] == pytest.approx(
        sps.wilcoxon(o["value"].to_numpy(), b["value"].to_numpy()).pvalue, rel=1e-12
    )


def test_ties_and_zero_differences_match_scipy():
    b = np.arange(10.0)
    d = np.array([1.0, 1.0, 1.0, -1.0, 2.0, 2.0, 0.0, 3.0, 0.0, 3.0])  # ties and zeros
    r = paired_wilcoxon(b, b + d, "higher")
    assert r.p_value == pytest.approx(sps.wilcoxon(b + d, b).pvalue, rel=1e-12)
    assert (r.improved, r.regressed, r.unchanged, r.n_paired) == (7, 1, 2, 10)
    assert not r.underpowered


def test_small_n_flagged_underpowered():
    b = np.array([10.0, 12.0, 11.0, 9.0, 13.0])
    r = paired_wilcoxon(b, b - 1.0, "lower")
    assert r.underpowered and "n=5" in r.note
    assert r.p_value == pytest.approx(sps.wilcoxon(b - 1.0, b).pvalue) == pytest.approx(0.0625)
    assert (r.improved, r.regressed) == (5, 0)


def test_all_zero_differences_flagged():
    b = np.linspace(1, 2, 8)
    r = paired_wilcoxon(b, b.copy(), "lower")
    assert r.underpowered and "all differences zero" in r.note
    assert r.p_value == 1.0 and (r.improved, r.regressed, r.unchanged) == (0, 0, 8)


def test_no_common_infants():
    r = paired_wilcoxon(np.array([1.0, np.nan]), np.array([np.nan, 2.0]), "lower")
    assert r.n_paired == 0 and r.underpowered and np.isnan(r.p_value)


def test_significance_marks():
    assert [significance_mark(p) for p in (0.0009, 0.001, 0.009, 0.049, 0.05, np.nan)] == [
        "***",
        "**",
        "**",
        "*",
        "",
        "",
    ]


def test_stats_table_has_baseline_rows_without_tests():
    st = stats_table(synthetic_per_infant(), "base")
    assert len(st) == 26
    assert st.loc[st.model == "base", "p_value"].isna().all()
    assert st.loc[st.model == "ours", "p_value"].notna().all()


def _write(dir_, df):
    dir_.mkdir(parents=True, exist_ok=True)
    df.to_csv(dir_ / "per_infant.csv", index=False)


def test_load_results_dedupes_and_renames(tmp_path):
    df = synthetic_per_infant()
    a = df.copy()
    b = df.copy()
    b.loc[b.model == "ours", "model"] = "ours2"
    c = df.copy()
    c.loc[c.model == "ours", "value"] += 1.0  # same name, different values
    _write(tmp_path / "runA", a)
    _write(tmp_path / "runB", b)
    _write(tmp_path / "runC", c)
    got = load_results([tmp_path / "runA", tmp_path / "runB"])
    assert sorted(got.model.unique()) == ["base", "ours", "ours2"]
    assert len(got) == 3 * 11 * 13  # baseline kept once
    got = load_results([tmp_path / "runA", tmp_path / "runC"])
    assert sorted(got.model.unique()) == ["base", "runA/ours", "runC/ours"]


def test_read_per_infant_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_per_infant(tmp_path)
    pd.DataFrame({"model": ["a"], "subject": ["s"], "value": [1.0]}).to_csv(
        tmp_path / "per_infant.csv", index=False
    )
    with pytest.raises(InputError, match="missing column"):
        read_per_infant(tmp_path)
    pd.DataFrame(
        {"model": ["a", "a"], "subject": ["s", "s"], "metric": ["gc5"] * 2, "value": [1.0, 2.0], "n": [3, 3]}
    ).to_csv(tmp_path / "per_infant.csv", index=False)
    with pytest.raises(InputError, match="two values"):
        read_per_infant(tmp_path)


def test_read_per_infant_nan_values(tmp_path):
    (tmp_path / "per_infant.csv").write_text(
        "model,subject,metric,value,n\nbase,s01,gc5,0.5,10\nbase,s02,gc5,,0\nbase,s03,gc5,nan,0\n"
    )
    df = read_per_infant(tmp_path)
    assert df["value"].isna().tolist() == [False, True, True]


def test_headline_medians_and_p_against_scipy():
    from reports.stats import headline

    rng = np.random.default_rng(3)
    base = rng.normal(0.3, 0.05, 9)
    dist = base + rng.normal(0.05, 0.02, 9)
    rows = [
        (m, f"s{i}", "pck10_body", v)
        for m, vals in (("base", base), ("distilled", dist))
        for i, v in enumerate(vals)
    ]
    rows.append(("distilled", "s9", "pck10_body", np.nan))  # an unscored infant is dropped
    df = pd.DataFrame(rows, columns=["model", "subject", "metric", "value"])
    h = headline(df, "base", "distilled", ["pck10_body", "gc10"])
    assert h["pck10_body"]["base"] == pytest.approx(np.median(base), rel=1e-12)
    assert h["pck10_body"]["distilled"] == pytest.approx(np.median(dist), rel=1e-12)
    assert h["pck10_body"]["p"] == pytest.approx(sps.wilcoxon(dist, base).pvalue, rel=1e-12)
    assert all(np.isnan(v) for v in h["gc10"].values())  # a metric nobody has
