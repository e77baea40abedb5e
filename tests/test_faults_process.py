"""Process faults observed from outside: a real SIGINT (Ctrl-C) to `mvbench evaluate` or `mvbench distill
train` exits 130 with one line, leaves earlier results untouched and nothing half-written; a real
SIGKILL while a table set is being written never leaves a mix of two sets once recovered."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from faults_util import cli, evaluate_args, hashes, write_tiny_cohort

RUN_CLI = "import sys; from mvbench.cli import run; sys.argv[0] = 'mvbench'; run()"

SLOW_PLUGIN = textwrap.dedent('''
    import pathlib, time

    class Slow:
        name = "slow"

        def __init__(self, marker):
            self.marker = pathlib.Path(marker)

        def predict(self, rec, cam, frames):
            self.marker.write_text("predicting")  # the run is inside the scoring loop now
            time.sleep(120)

    def make(marker):
        return Slow(marker)
''')


def _tables(out):
    return {k: v for k, v in hashes(out).items() if "/" not in k}


def _env():
    return dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")


def _sigint_default():
    """The child's SIGINT disposition back to the default before it execs: a shell runs background
    jobs (``cmd &``, ``nohup``) with SIGINT ignored and children inherit that, and a Python started
    with SIGINT ignored installs no KeyboardInterrupt handler — Ctrl-C cannot reach it, rightly, so
    a test suite run in the background would otherwise wait out the slow model instead."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt_once(proc, marker, timeout_s: float, never: str) -> str:
    """Wait until the running command writes ``marker``, send it a real SIGINT (Ctrl-C), and return
    its stderr; the process is killed if anything goes wrong."""
    try:
        deadline = time.monotonic() + timeout_s
        while not marker.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, never
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        return proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            proc.kill()


def test_worst_2_ctrl_c_exits_130_with_one_line(tmp_path):
    """Worst #2: Ctrl-C exited 0 and printed nothing, so `evaluate && report` went on with stale tables."""
    cohort = write_tiny_cohort(tmp_path / "cohort")
    out = tmp_path / "out"
    assert cli(*evaluate_args(cohort, out))[0] == 0
    before = _tables(out)
    (tmp_path / "slow.py").write_text(SLOW_PLUGIN)
    marker = tmp_path / "marker"
    proc = subprocess.Popen([sys.executable, "-c", RUN_CLI, "evaluate", str(cohort), "--model", "keypoints:sapiens",
                             "--model", f"module:{tmp_path / 'slow.py'}:make:marker='{marker}'", "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                             preexec_fn=_sigint_default)
    err = _interrupt_once(proc, marker, 120, "the run never reached the model")
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1].startswith("mvbench: interrupted (Ctrl-C)")
    assert _tables(out) == before


SLOW_TEACHER = textwrap.dedent('''
    import pathlib, time

    def make(marker):
        def label(recording, camera, frame_index, bbox, crop_hw):
            pathlib.Path(marker).write_text("labelling")  # the trainer is loading its first frames
            time.sleep(120)
        return label
''')


def test_worst_2_ctrl_c_in_distill_train_exits_130(tmp_path):
    from mvbench.synth import SynthConfig, write_cohort

    write_cohort(tmp_path / "cohort", SynthConfig(subjects=1, train_subjects=2, frames=30, cameras=2,
                                                  recordings_per_session=1, seed=2), overwrite=True)
    (tmp_path / "teacher.py").write_text(SLOW_TEACHER)
    marker = tmp_path / "marker"
    cfg = tmp_path / "train.toml"
    teacher = f"module:{tmp_path / 'teacher.py'}:make:marker='{marker}'"
    cfg.write_text(f'[data]\ncohort = "cohort"\nteacher = "{teacher}"\ncrop_hw = [32, 24]\nmesh_spacing_mm = 30.0\n'
                   '[features]\ntoken_dim = 32\nhidden = 32\n[optim]\nsteps = 2\nwarmup_steps = 1\n')
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", RUN_CLI, "distill", "train", str(cfg), "--out", str(run),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                             preexec_fn=_sigint_default)
    err = _interrupt_once(proc, marker, 240, "the trainer never asked the teacher")
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert [ln for ln in err.splitlines() if ln.strip()][-1].startswith("mvbench: interrupted (Ctrl-C)")
    assert not list(run.rglob("*.tmp")) and not (run / "checkpoints").exists()  # nothing half-written


WRITER = textwrap.dedent('''
    import sys
    from mvbench.evaluate.harness import Evaluation
    from mvbench.evaluate.outputs import write_outputs

    out = sys.argv[1]
    i = 0
    while True:  # every set differs from the one before (its model names and problem text)
        i += 1
        ev = Evaluation([f"m{i}"], [], [dict(model=f"m{i}", subject="s", session="x", recording="r", camera="c",
                                            problem=f"set {i}")])
        write_outputs(out, ev)
        print(i, flush=True)
''')


@pytest.mark.parametrize("delay_s", [0.3, 0.7, 1.3])
def test_sigkill_between_table_writes_never_mixes_two_sets(tmp_path, delay_s):
    """Worst #9: a SIGKILL between table writes left a mixed set of new and old tables."""
    import hashlib

    from mvbench.evaluate.outputs import MANIFEST, read_manifest, recover_outputs

    out = tmp_path / "out"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True, env=_env())
    first = proc.stdout.readline()  # one complete set exists
    assert first.strip() == "1"
    time.sleep(delay_s)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    recover_outputs(out)
    manifest = read_manifest(out)
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted(list(manifest["files"]) + [MANIFEST])
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest, name
    (model,) = manifest["models"]
    assert f"{model}," in (out / "problems.csv").read_text()  # the tables are of the manifest's set
