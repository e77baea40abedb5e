"""Process faults observed from outside: a real SIGINT (Ctrl-C) or SIGTERM (`kill`, a batch system's time
limit) to `mvbench evaluate` or `mvbench distill train` exits 130 or 143 with one line, leaves earlier
results untouched and nothing half-written; a real SIGKILL while a table set is being written never
leaves a mix of two sets once recovered; the temporary a SIGKILLed writer leaves is removed by the
next run into that folder (a live writer's is not), a checkpoint's by the resume."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from faults_util import RUN_CLI, child_env, cli, evaluate_args, hashes, write_tiny_cohort

SLOW_PLUGIN = textwrap.dedent("""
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
""")


def _tables(out):
    return {k: v for k, v in hashes(out).items() if "/" not in k}


_env = child_env


def _sigint_default():
    """The child's SIGINT disposition back to the default before it execs: a shell runs background
    jobs (``cmd &``, ``nohup``) with SIGINT ignored and children inherit that, and a Python started
    with SIGINT ignored installs no KeyboardInterrupt handler — Ctrl-C cannot reach it, rightly, so
    a test suite run in the background would otherwise wait out the slow model instead."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


SIGNALS = {
    "SIGINT": (signal.SIGINT, 130, "mvbench: interrupted (Ctrl-C)"),
    "SIGTERM": (signal.SIGTERM, 143, "mvbench: terminated (SIGTERM)"),
}


def _interrupt_once(proc, marker, timeout_s: float, never: str, sig=signal.SIGINT) -> str:
    """Wait until the running command writes ``marker``, send it a real ``sig`` (SIGINT: Ctrl-C), and
    return its stderr; the process is killed if anything goes wrong."""
    try:
        deadline = time.monotonic() + timeout_s
        while not marker.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, never
            time.sleep(0.05)
        proc.send_signal(sig)
        return proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_worst_2_ctrl_c_exits_130_with_one_line(tmp_path, name):
    """Worst #2: Ctrl-C exited 0 and printed nothing, so `evaluate && report` went on with stale tables.
    SIGTERM, Python's default death without any ``finally``, now exits 143 the same way."""
    sig, code, line = SIGNALS[name]
    cohort = write_tiny_cohort(tmp_path / "cohort")
    out = tmp_path / "out"
    assert cli(*evaluate_args(cohort, out))[0] == 0
    before = _tables(out)
    (tmp_path / "slow.py").write_text(SLOW_PLUGIN)
    marker = tmp_path / "marker"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            RUN_CLI,
            "evaluate",
            str(cohort),
            "--model",
            "keypoints:sapiens",
            "--model",
            f"module:{tmp_path / 'slow.py'}:make:marker='{marker}'",
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        preexec_fn=_sigint_default,
    )
    err = _interrupt_once(proc, marker, 120, "the run never reached the model", sig)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1].startswith(line)
    assert _tables(out) == before
    assert not list(out.rglob("*.tmp")) and not [p.name for p in out.iterdir() if p.name.startswith(".")]


SLOW_TEACHER = textwrap.dedent("""
    import pathlib, time

    def make(marker):
        def label(recording, camera, frame_index, bbox, crop_hw):
            pathlib.Path(marker).write_text("labelling")  # the trainer is loading its first frames
            time.sleep(120)
        return label
""")


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_worst_2_ctrl_c_in_distill_train_exits_130(tmp_path, name):
    from mvbench.synth import SynthConfig, write_cohort

    sig, code, line = SIGNALS[name]
    write_cohort(
        tmp_path / "cohort",
        SynthConfig(subjects=1, train_subjects=2, frames=30, cameras=2, recordings_per_session=1, seed=2),
        overwrite=True,
    )
    (tmp_path / "teacher.py").write_text(SLOW_TEACHER)
    marker = tmp_path / "marker"
    cfg = tmp_path / "train.toml"
    teacher = f"module:{tmp_path / 'teacher.py'}:make:marker='{marker}'"
    cfg.write_text(
        f'[data]\ncohort = "cohort"\nteacher = "{teacher}"\ncrop_hw = [32, 24]\nmesh_spacing_mm = 30.0\n'
        "[features]\ntoken_dim = 32\nhidden = 32\n[optim]\nsteps = 2\nwarmup_steps = 1\n"
    )
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", RUN_CLI, "distill", "train", str(cfg), "--out", str(run), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        preexec_fn=_sigint_default,
    )
    err = _interrupt_once(proc, marker, 240, "the trainer never asked the teacher", sig)
    assert proc.returncode == code and "Traceback" not in err, err
    assert [ln for ln in err.splitlines() if ln.strip()][-1].startswith(line)
    assert not list(run.rglob("*.tmp")) and not (run / "checkpoints").exists()  # nothing half-written
    assert not list(tmp_path.glob(".*.lock"))  # the run's writer lock went with it


WRITER = textwrap.dedent("""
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
""")


@pytest.mark.parametrize("delay_s", [0.3, 0.7, 1.3])
def test_sigkill_between_table_writes_never_mixes_two_sets(tmp_path, delay_s):
    """Worst #9: a SIGKILL between table writes left a mixed set of new and old tables."""
    import hashlib

    from mvbench.evaluate.outputs import MANIFEST, read_manifest, recover_outputs

    out = tmp_path / "out"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True, env=_env()
    )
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


HALF_WRITER = textwrap.dedent("""
    import sys, time
    from mvbench._atomic import atomic_path

    with atomic_path(sys.argv[1]) as tmp:
        tmp.write_bytes(b"half a file")
        print(tmp, flush=True)
        time.sleep(120)
""")


def _half_written(target, kill: bool):
    """A real process in the middle of an atomic write of ``target``: ``(process, its temporary)``,
    the process SIGKILLed (its temporary stays, as after a power cut) or left running."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HALF_WRITER, str(target)], stdout=subprocess.PIPE, text=True, env=_env()
    )
    tmp = Path(proc.stdout.readline().strip())
    assert tmp.is_file() and f".{proc.pid}-" in tmp.name
    if kill:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    return proc, tmp


def test_next_run_removes_a_killed_writers_temporaries_only(tmp_path):
    cohort = write_tiny_cohort(tmp_path / "cohort")
    out = tmp_path / "out"
    assert cli(*evaluate_args(cohort, out))[0] == 0
    _, dead = _half_written(out / "cache" / "results" / "x.json", kill=True)
    live, alive = _half_written(out / "summary.md", kill=False)
    try:
        assert dead.exists() and alive.exists()
        code, err = cli(*evaluate_args(cohort, out))
        assert code == 0, err
        assert not dead.exists()  # its writer is gone: removed
        assert alive.exists()  # its writer still runs: left alone
    finally:
        live.kill()
        live.wait(timeout=30)


def test_resume_removes_the_checkpoint_a_killed_save_left(tmp_path):
    """A SIGTERM'd or SIGKILLed `distill train` left `.step_….npz.<pid>.….tmp` that no resume removed."""
    import numpy as np

    from distill import checkpoint as ckpt

    run = tmp_path / "run"
    ckpt.save_run_checkpoint(
        run,
        head={"w": np.zeros((3, 2), np.float32)},
        opt_state=None,
        step=10,
        spec=ckpt.CheckpointSpec(config_text="", layout_json="{}", token_dim=2, hidden=3),
    )
    _, stale = _half_written(run / "checkpoints" / "step_00000020.npz", kill=True)
    before = hashes(run)
    assert any(".tmp" in k for k in before)
    (tmp_path / "cohort").mkdir()
    cfg = tmp_path / "train.toml"
    cfg.write_text('[data]\ncohort = "cohort"\n[optim]\nsteps = 10\nwarmup_steps = 1\n')
    code, err = cli("distill", "train", cfg, "--out", run, "--resume", "--no-progress")
    assert code == 2  # the stored config (empty) is not this one: refused, as before …
    assert not stale.exists()  # … but the dead save's temporary is gone
    assert hashes(run) == {k: v for k, v in before.items() if ".tmp" not in k}  # and nothing else changed
    assert ckpt.latest_checkpoint(run).name == "step_00000010.npz"


def test_another_machines_temporary_is_not_judged_from_here(tmp_path):
    """On a shared file system a cluster worker on another machine writes beside us: its pid says
    nothing here, so its temporary stays; a dead writer's of this machine goes."""
    from mvbench import _atomic

    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    dead = int(done.stdout)  # a process that has exited
    other_host = "0" * 8 if _atomic.HOST_TAG != "0" * 8 else "1" * 8
    ours = tmp_path / f".x.json.{dead}-{_atomic.HOST_TAG}.abcd1234.tmp"
    theirs = tmp_path / f".y.json.{dead}-{other_host}.abcd1234.tmp"
    for p in (ours, theirs):
        p.write_text("half")
    assert _atomic.remove_stale(tmp_path) == [ours]
    assert not ours.exists() and theirs.exists()
