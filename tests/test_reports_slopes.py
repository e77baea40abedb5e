"""Slope plots inspected through the figure objects: axis direction, line colours, titles."""

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from reports.slopes import MEAN_LINEWIDTH, REGRESS_COLOR, save_figure, slope_figure
from reports.synthetic import synthetic_per_infant

RED = to_rgba(REGRESS_COLOR)


@pytest.fixture(scope="module")
def fig():
    df = synthetic_per_infant(regress={"reproj_px": [2, 6], "gc10": [0], "pck10_body": []})
    df.loc[(df.model == "ours") & (df.metric == "gc10") & (df.subject == "s11"), "value"] = np.nan
    return slope_figure(df, "base", "ours", metrics=["reproj_px", "gc10", "pck10_body"]), df


def panels(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def infant_lines(ax):
    return {
        ln.get_gid().split(":", 1)[1]: ln for ln in ax.lines if (ln.get_gid() or "").startswith("infant:")
    }


def test_inverted_axis_only_for_lower_is_better(fig):
    f, _ = fig
    reproj, gc10, pck = panels(f)
    assert reproj.yaxis_inverted()
    assert not gc10.yaxis_inverted() and not pck.yaxis_inverted()


def test_red_lines_exactly_the_regressing_infants(fig):
    f, df = fig
    for ax, metric, lower in zip(panels(f), ["reproj_px", "gc10", "pck10_body"], [True, False, False]):
        b = df[(df.model == "base") & (df.metric == metric)].set_index("subject")["value"]
        o = df[(df.model == "ours") & (df.metric == metric)].set_index("subject")["value"]
        diff = (o - b).dropna()
        regressing = set(diff.index[(diff > 0) if lower else (diff < 0)])
        lines = infant_lines(ax)
        assert set(lines) == set(diff.index)  # NaN pair (gc10, s11) not drawn
        red = {s for s, ln in lines.items() if to_rgba(ln.get_color()) == RED}
        assert red == regressing
        for s, ln in lines.items():  # each line runs baseline → model values
            assert np.allclose(ln.get_ydata(), [b[s], o[s]])
        improved = len(diff) - len(regressing) - int((diff == 0).sum())
        assert f"improved {improved} · regressed {len(regressing)}" in ax.get_title()
    assert {s for s, ln in infant_lines(panels(f)[0]).items() if to_rgba(ln.get_color()) == RED} == {
        "s03",
        "s07",
    }


def test_mean_line_black_heavy_with_sem(fig):
    f, df = fig
    ax = panels(f)[1]  # gc10, one infant missing in the model
    (mean,) = [ln for ln in ax.lines if ln.get_gid() == "cohort_mean"]
    assert to_rgba(mean.get_color()) == to_rgba("black")
    assert mean.get_linewidth() == MEAN_LINEWIDTH
    assert all(mean.get_linewidth() > ln.get_linewidth() for ln in infant_lines(ax).values())
    b = df[(df.model == "base") & (df.metric == "gc10")].set_index("subject")["value"]
    o = df[(df.model == "ours") & (df.metric == "gc10")].set_index("subject")["value"].dropna()
    assert np.allclose(mean.get_ydata(), [b[o.index].mean(), o.mean()])
    # error bar segments span mean ± SEM at each end
    segs = {float(sg[0, 0]): np.ptp(sg[:, 1]) / 2 for sg in ax.collections[0].get_segments()}
    for x, v in ((0.0, b[o.index].to_numpy()), (1.0, o.to_numpy())):
        assert segs[x] == pytest.approx(np.std(v, ddof=1) / np.sqrt(len(v)))


def test_save_png_pdf(fig, tmp_path):
    f, _ = fig
    paths = save_figure(f, tmp_path / "slopes_ours")
    assert [p.name for p in paths] == ["slopes_ours.png", "slopes_ours.pdf"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paths[1].read_bytes()[:5] == b"%PDF-"


def test_no_pairs_raises():
    df = synthetic_per_infant()
    with pytest.raises(ValueError, match="no metric"):
        slope_figure(df, "base", "ours", metrics=["unknown"])


def test_legend_names_the_heavy_line_and_axes_carry_units(fig):
    from reports.slopes import MEAN_LABEL

    f, _ = fig
    (legend,) = f.legends
    assert [t.get_text() for t in legend.get_texts()] == ["one infant", "one infant, worse", MEAN_LABEL]
    assert MEAN_LABEL == "cohort mean ± 1 SEM"
    heavy = [h for h in legend.legend_handles if h.get_linewidth() == MEAN_LINEWIDTH]
    assert len(heavy) == 1 and heavy[0].get_label() == MEAN_LABEL
    titles = [ax.get_title().splitlines()[0] for ax in panels(f)]
    assert titles == ["Reprojection (px) ↓", "GC@10 px ↑", "Body PCK@10 px ↑"]
    ylabels = [ax.get_ylabel() for ax in panels(f)]
    assert ylabels[0].endswith("px") and all("10 px" in y for y in ylabels[1:])
