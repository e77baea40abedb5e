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
    worst = steps["calibrate"]["result"]["worst"]
    assert worst["rms_px"] < 0.6 and worst["focal_pct"] < 1.0 and worst["centre_mm"] < 10.0
    assert steps["reference"]["result"]["median_mm"] < 8.0  # 2 px detection noise, 960×540 rig

    per_infant = pd.read_csv(out / "eval" / "per_infant.csv")
    assert set(per_infant.model) == {"sapiens", "base", "distilled"}
    wide = per_infant[per_infant.metric == "pck10_body"].pivot(index="subject", columns="model", values="value")
    assert len(wide) == 6
    np.testing.assert_allclose(wide["sapiens"], 1.0)  # the reference against itself
    assert wide["distilled"].median() > wide["base"].median()  # distillation moves toward the teacher
    index = (out / "report" / "index.md").read_text()
    assert "slopes_distilled.png" in index and (out / "report" / "losses.md").exists()

    t0 = time.perf_counter()
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    assert time.perf_counter() - t0 < max(20.0, first / 4)  # every step reused
    assert "cached" in capsys.readouterr().out
    again = pd.read_csv(out / "eval" / "per_infant.csv")
    pd.testing.assert_frame_equal(per_infant, again)
