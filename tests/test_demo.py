"""`mvbench demo --quick`: the whole study end to end, then a cached second run."""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd
import pytest

from mvbench.cli import main


@pytest.mark.slow
def test_quick_demo_end_to_end_and_cached_rerun(tmp_path, capsys):
    out = tmp_path / "demo"
    t0 = time.perf_counter()
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    first = time.perf_counter() - t0
    printed = capsys.readouterr().out
    assert "PCK@10 body" in printed and "PA-MPJPE core11" in printed and "Wilcoxon p" in printed

    steps = json.loads((out / "steps.json").read_text())
    assert set(steps) == {"synth", "calibrate", "reference", "distill", "evaluate", "report"}
    # the quick demo's own numbers (960×540 images, 24 board frames; the README's are the full
    # demo's): measured in four runs on 2026-12-16 as worst camera RMS 0.28–0.30 px, focal
    # 0.41–0.42 %, rotation 0.53–0.69°, centre 3.55–3.61 mm; reference median 4.17–4.18 mm, 95th
    # percentile 15.0–15.2 mm. Bounds: the worst run + ~30 % (calibration), ±20 % (reference).
    worst = steps["calibrate"]["result"]["worst"]
    assert worst["rms_px"] < 0.40 and worst["focal_pct"] < 0.55 and worst["centre_mm"] < 4.7
    assert worst["rotation_deg"] < 0.9
    ref = steps["reference"]["result"]
    assert 3.4 < ref["median_mm"] < 5.0 and ref["p95_mm"] < 18.5  # 2 px detection noise

    per_infant = pd.read_csv(out / "eval" / "per_infant.csv")
    assert set(per_infant.model) == {"sapiens", "base", "distilled"}
    wide = per_infant[per_infant.metric == "pck10_body"].pivot(
        index="subject", columns="model", values="value"
    )
    assert len(wide) == 6
    np.testing.assert_allclose(wide["sapiens"], 1.0)  # the reference against itself
    # the published objective (seed 0, against the published-method reference; every infant better
    # on both, Wilcoxon p = 0.031, the smallest p 6 pairs allow). Measured body PCK@10 0.113 → 0.205,
    # PA-MPJPE core11 21.2 → 16.3 mm on an Intel Xeon (2026-12-16) and PCK@10 0.113 → 0.235 on an AMD
    # EPYC (2026-12-23, the same code): the trained model depends on the CPU (XLA's vectorised
    # float reductions differ), the base model and the reference do not
    assert 0.10 < wide["base"].median() < 0.125 and 0.18 < wide["distilled"].median() < 0.26
    mm = per_infant[per_infant.metric == "pa_mpjpe_core11_mm"].pivot(
        index="subject", columns="model", values="value"
    )
    assert 20.0 < mm["base"].median() < 23.5 and 15.0 < mm["distilled"].median() < 17.5
    # "every infant better" must not hang on rounding: each infant's gain keeps a margin (smallest
    # measured: +0.052 PCK, −1.67 mm) far above what a change of summation order in the projection
    # moves a trained result (≤ 0.004 PCK and ≤ 0.10 mm per infant, measured when the teacher's
    # projection became the crop camera's: issue 17)
    assert (wide["distilled"] - wide["base"]).min() > 0.03
    assert (mm["base"] - mm["distilled"]).min() > 1.0
    head = steps["report"]["result"]["headline"]
    assert head["pck10_body"]["p"] < 0.05 and head["pa_mpjpe_core11_mm"]["p"] < 0.05
    # the loss composition from the run's own log: the keypoint groups dominate (paper: 98 %)
    from reports.losses import loss_composition, read_train_log

    comp = loss_composition(read_train_log(out / "runs" / "distilled" / "log.csv"), split="val")
    assert comp[comp.term.str.startswith("kpt_")]["percent"].sum() > 85.0
    index = (out / "report" / "index.md").read_text()
    assert "slopes_distilled.png" in index and (out / "report" / "losses.md").exists()

    t0 = time.perf_counter()
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    assert time.perf_counter() - t0 < max(20.0, first / 4)  # every step reused
    assert "cached" in capsys.readouterr().out
    again = pd.read_csv(out / "eval" / "per_infant.csv")
    pd.testing.assert_frame_equal(per_infant, again)


def test_step_cache_reuses_a_step_under_the_same_key_and_reruns_a_changed_one(tmp_path):
    from distill.demo_pipeline import StepCache, step_key

    calls, lines, heads = [], [], []

    def step(value):
        calls.append(value)
        return {"value": value}

    path = tmp_path / "steps.json"
    cache = StepCache(path, lines.append, heads.append)
    assert cache.run(1, "first", "a", step_key("a", 1), lambda: step(1)) == {"value": 1}
    assert heads == ["1. first"] and lines[-1].startswith("   done in ")
    again = StepCache(path, lines.append, heads.append)  # a second run reads steps.json
    assert again.fresh("a", step_key("a", 1)) and not again.fresh("a", step_key("a", 2))
    assert again.run(1, "first", "a", step_key("a", 1), lambda: step(99)) == {"value": 1}
    assert calls == [1] and lines[-1].startswith("1. first — cached (")
    assert again.run(1, "first", "a", step_key("a", 2), lambda: step(2)) == {"value": 2}  # a new key
    assert json.loads(path.read_text())["a"]["result"] == {"value": 2}
    forced = StepCache(path, lines.append, force=True)
    forced.run(1, "first", "a", step_key("a", 2), lambda: step(3))
    assert calls == [1, 2, 3] and lines[-2] == "1. first"  # no heading callable: the heading is a line
