"""Output files: modes follow the umask like any ordinary tool (0644 under umask 022, not 0600), and
the result cache notices a changed input even when its size and mtime are unchanged."""

from __future__ import annotations

import contextlib
import os
import stat

import numpy as np
import pandas as pd
import pytest

from faults_util import cli, evaluate_args, one_camera_file, write_tiny_cohort
from mvbench import io


@contextlib.contextmanager
def umask(mask):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def _mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


@pytest.mark.parametrize("mask, file_mode, dir_mode", [(0o022, 0o644, 0o755), (0o027, 0o640, 0o750)])
def test_worst_8_modes_follow_the_umask(tmp_path, mask, file_mode, dir_mode):
    """Worst #8: every file written was 0600 whatever the umask."""
    from distill import checkpoint as ckpt

    with umask(mask):
        assert io.current_umask() == mask
        io.write_text(tmp_path / "a.txt", "x")
        io.save_npz(tmp_path / "b.npz", a=np.zeros(3))
        ckpt.save_run_checkpoint(
            tmp_path / "run",
            head={"w": np.zeros(2)},
            opt_state=None,
            step=1,
            spec=ckpt.CheckpointSpec(config_text="", layout_json="{}", token_dim=1, hidden=1),
        )
        cohort = write_tiny_cohort(tmp_path / "cohort")
        out = tmp_path / "out"
        assert cli(*evaluate_args(cohort, out))[0] == 0
    files = [
        tmp_path / "a.txt",
        tmp_path / "b.npz",
        tmp_path / "run" / "checkpoints" / "step_00000001.npz",
        tmp_path / "run" / "checkpoints" / "LATEST",
        one_camera_file(cohort),
        next(cohort.glob("*/*/session.toml")),
        out / "summary.md",
        out / "per_infant.csv",
        out / "manifest.json",
    ]
    files += list((out / "cache").rglob("*.*"))
    assert {str(p): oct(_mode(p)) for p in files} == {str(p): oct(file_mode) for p in files}
    dirs = [out, out / "cache", tmp_path / "run" / "checkpoints"]
    assert {str(p): oct(_mode(p)) for p in dirs} == {str(p): oct(dir_mode) for p in dirs}


def test_worst_9_cache_sees_a_change_with_the_same_size_and_mtime(tmp_path):
    """Worst #9: a 40 px change with the same size and mtime served a stale cached result."""
    cohort = write_tiny_cohort(tmp_path / "cohort")
    target = one_camera_file(cohort, source="sam3d-sim")
    with np.load(target) as z:
        arrays = {k: z[k] for k in z.files}
    np.savez(target, **arrays)  # uncompressed: an edit of the values keeps the file size
    out = tmp_path / "out"
    assert cli(*evaluate_args(cohort, out))[0] == 0
    first = pd.read_csv(out / "per_recording.csv")
    st = target.stat()
    arrays["keypoints"][:, :, 0] += 40.0  # shift every x by 40 px
    np.savez(target, **arrays)
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert target.stat().st_size == st.st_size and target.stat().st_mtime_ns == st.st_mtime_ns
    assert cli(*evaluate_args(cohort, out))[0] == 0
    second = pd.read_csv(out / "per_recording.csv")
    fresh_out = tmp_path / "fresh"
    assert cli(*evaluate_args(cohort, fresh_out))[0] == 0
    fresh = pd.read_csv(fresh_out / "per_recording.csv")
    pd.testing.assert_frame_equal(second, fresh)  # what a cache-less run gives
    key = ["model", "subject", "session", "recording", "metric"]
    moved = first.merge(second, on=key).query("model == 'sam3d-sim' and metric == 'reproj_px'")
    assert (moved["value_y"] > moved["value_x"] + 1.0).any()  # and it differs from the stale one


def test_digest_memo_is_per_stat(tmp_path):
    from mvbench.io import file_digest

    p = tmp_path / "f.bin"
    p.write_bytes(b"a" * 100)
    d1 = file_digest(p)
    st = p.stat()
    p.write_bytes(b"b" * 100)
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    d2 = file_digest(p)
    assert d1 != d2 and d1.split(":")[:2] == d2.split(":")[:2]
    assert file_digest(tmp_path / "missing") == "missing"
