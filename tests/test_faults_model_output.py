"""Model sources (plug-ins) that return malformed output: each is a real module file loaded through
``--model module:FILE:factory``. The output is validated where the harness receives it; the bad
camera is reported with the model and camera named, the rest of the run is scored, and the exit
code is 2 (one unusable input per recording) unless --allow-unusable. A plug-in that breaks outside predict() gives
one line and exit code 1, never a traceback (--debug shows it)."""

from __future__ import annotations

import textwrap

import pandas as pd
import pytest

from faults_util import cli, error_lines, write_tiny_cohort

PLUGIN = textwrap.dedent("""
    import numpy as np
    from mvbench.keypoints import KeypointSet
    from mvbench.sources.keypoints import KeypointsSource


    class Broken:
        def __init__(self, kind):
            self.kind, self.inner, self.name = kind, KeypointsSource("sam3d-sim"), "plug"

        def predict(self, rec, cam, frames):
            kp = self.inner.predict(rec, cam, frames)
            if cam != "cam02" or kp is None:
                return kp
            k, fi = kp.keypoints.copy(), kp.frame_index.copy()
            if self.kind == "xy2":
                return KeypointSet(k[..., :2], fi, kp.layout)
            if self.kind == "wrong_j":
                return KeypointSet(k[:, :69], fi, kp.layout)
            if self.kind == "ndarray":
                return k
            if self.kind == "short_frame_index":
                return KeypointSet(k, fi[:-1], kp.layout)
            if self.kind == "nan_conf":
                k[:, :, 2] = np.where(np.isfinite(k[:, :, 0]), np.nan, k[:, :, 2])
                return KeypointSet(k, fi, kp.layout)
            if self.kind == "conf5":
                k[:, :, 2] *= 5
                return KeypointSet(k, fi, kp.layout)
            if self.kind == "zero_frames":
                return KeypointSet(k, np.zeros_like(fi), kp.layout)
            if self.kind == "raises":
                raise RuntimeError("CUDA out of memory")
            raise AssertionError(self.kind)


    def make(kind="xy2"):
        return Broken(kind)


    class BadName:
        @property
        def name(self):
            raise RuntimeError("plug-in bug")

        def predict(self, rec, cam, frames):
            return None


    def bad_name():
        return BadName()
""")

CASES = {
    "xy2": "'keypoints' must be (T, J, 3)",
    "wrong_j": "layout mhr70 has 70 keypoints but 'keypoints' has 69",
    "ndarray": "predict() returned numpy.ndarray, not a mvbench.KeypointSet",
    "short_frame_index": "'frame_index' must be (",
    "nan_conf": "NaN confidence on",
    "conf5": "confidence outside [0, 1]",
    "zero_frames": "'frame_index' is not strictly increasing",
    "raises": "model plug failed on camera cam02 (RuntimeError: CUDA out of memory)",
}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("plug")
    (root / "plug.py").write_text(PLUGIN)
    return write_tiny_cohort(root / "cohort"), root / "plug.py"


@pytest.mark.parametrize("kind", sorted(CASES))
def test_worst_6_bad_model_output_is_reported_not_fatal_nor_scored(setup, tmp_path, kind):
    """Worst #6: these aborted the run with a traceback or were scored silently."""
    cohort, plug = setup
    out = tmp_path / "out"
    code, err = cli(
        "evaluate",
        cohort,
        "--model",
        "keypoints:sapiens",
        "--model",
        f"module:{plug}:make:kind='{kind}'",
        "--out",
        out,
        "--no-progress",
    )
    assert code == 2 and "Traceback" not in err
    # cam02 of each of the 2 recordings
    tables = out / "partial"
    assert error_lines(err) == [
        f"mvbench: error: {tables / 'problems.csv'}: 2 input(s) unusable (corrupt or invalid "
        f"file, rejected model output): the tables without them are in {tables} and {out}'s "
        f"own tables are unchanged; fix the inputs, or pass --allow-unusable to write the "
        f"tables to {out}"
    ]
    problems = pd.read_csv(tables / "problems.csv")
    bad = problems[problems["model"] == "plug"]
    assert len(bad) == 2 and (bad["camera"] == "cam02").all()
    assert bad["problem"].str.contains(CASES[kind], regex=False).all(), bad["problem"].iloc[0]
    if kind != "raises":
        assert bad["problem"].str.startswith("model plug camera cam02: ").all()
    per = pd.read_csv(tables / "per_infant.csv").query("metric == 'reproj_px'")
    assert (per["n"] > 0).all()  # both models scored, plug on its two good cameras
    cov = pd.read_csv(tables / "coverage.csv").query("model == 'plug'")
    assert (cov["cameras_with_output"] == 2).all()


def test_plugin_bug_outside_predict_is_one_line_exit_1(setup, tmp_path):
    cohort, plug = setup
    args = [
        "evaluate",
        cohort,
        "--model",
        f"module:{plug}:bad_name",
        "--out",
        tmp_path / "o",
        "--no-progress",
    ]
    code, err = cli(*args)
    assert code == 1 and "Traceback" not in err
    (line,) = error_lines(err)
    assert line.startswith("mvbench: internal error: RuntimeError: plug-in bug") and "--debug" in line
    code, err = cli("--debug", *args)
    assert code == 1 and "Traceback (most recent call last)" in err
    assert not (tmp_path / "o").exists()


def test_factory_failure_is_bad_input(setup, tmp_path):
    cohort, plug = setup
    code, err = cli(
        "evaluate", cohort, "--model", f"module:{plug}:make:kind=1,extra=2", "--out", tmp_path / "o"
    )
    assert code == 2
    (line,) = error_lines(err)
    assert "make(kind=, extra=) failed (TypeError" in line and not (tmp_path / "o").exists()
