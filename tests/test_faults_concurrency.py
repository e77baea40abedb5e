"""One writer per output folder (issue 32, "One writer per output folder"), with real processes.

Six `mvbench evaluate` runs into one --out used to share one staging folder: some exited 1, one
left a table set whose manifest no longer matched while another reported success. Now a second
run exits 2 naming the first (its pid and command) or, with --wait, waits for it; each run stages
its tables in a folder of its own; a lock whose holder was killed blocks nobody; and a reader
(`mvbench report`) never takes a set another live process is still writing.
"""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from faults_util import (
    RUN_CLI,
    child_env,
    cli,
    cli_process,
    copy_tree,
    error_lines,
    evaluate_args,
    hashes,
    openpose_folders,
    write_tiny_cohort,
)

GATE_PLUGIN = textwrap.dedent('''
    import pathlib, time

    class Gate:
        """A model that holds the run inside its scoring loop until the release file exists."""
        name = "gate"

        def __init__(self, marker, release):
            self.marker, self.release = pathlib.Path(marker), pathlib.Path(release)

        def predict(self, rec, cam, frames):
            self.marker.write_text("predicting")
            deadline = time.monotonic() + 120
            while not self.release.exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            return None

    def make(marker, release):
        return Gate(marker, release)
''')


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return write_tiny_cohort(tmp_path_factory.mktemp("lock") / "cohort")


def _wait_for(path: Path, proc, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def _consistent(out: Path) -> dict:
    """The manifest of ``out``, checked: exactly its files, each with its digest, nothing staged."""
    manifest = json.loads((out / "manifest.json").read_text())
    tables = sorted(p.name for p in out.iterdir() if p.is_file())
    assert tables == sorted([*manifest["files"], "manifest.json"])
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest, name
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "a staging folder or lock file left"
    assert not list(out.rglob("*.tmp"))
    return manifest


def _kill(*procs) -> None:
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(timeout=30)


def test_second_evaluate_exits_2_naming_the_first_and_wait_waits(base, tmp_path):
    cohort, out = base, tmp_path / "out"
    (tmp_path / "gate.py").write_text(GATE_PLUGIN)
    marker, release = tmp_path / "marker", tmp_path / "release"
    gate = f"module:{tmp_path / 'gate.py'}:make:marker='{marker}',release='{release}'"
    first = cli_process(
        "evaluate", cohort, "--model", "keypoints:sapiens", "--model", gate, "--out", out, "--no-progress"
    )
    waiting = None
    try:
        _wait_for(marker, first)  # the first run holds the lock, inside its scoring loop
        before = hashes(out)
        second = subprocess.run(
            [sys.executable, "-c", RUN_CLI, *evaluate_args(cohort, out)],
            capture_output=True,
            text=True,
            env=child_env(),
            timeout=120,
        )
        assert second.returncode == 2, second.stderr
        assert error_lines(second.stderr) == [
            f"mvbench: error: {out}: another mvbench evaluate (pid {first.pid}) is writing {out}; wait for it to "
            f"finish (or pass --wait to wait for it)"
        ]
        assert hashes(out) == before  # the refused run wrote nothing
        waiting = cli_process(*evaluate_args(cohort, out, "--wait"))
        time.sleep(2.0)
        assert waiting.poll() is None  # blocked on the lock, not running beside the first
        release.write_text("go")
        assert first.wait(timeout=120) == 0, first.communicate()
        _, err = waiting.communicate(timeout=120)
        assert waiting.returncode == 0, err
        assert f"waiting for mvbench evaluate (pid {first.pid}), which is writing {out}" in err
    finally:
        release.write_text("go")
        _kill(first, waiting)
    manifest = _consistent(out)
    assert manifest["models"] == ["sapiens", "sam3d-sim"]  # the set of the run that finished last


def test_runs_started_together_serialise_and_leave_one_consistent_set(base, tmp_path):
    """The issue's case: several evaluate runs into one --out at once (--wait): all exit 0, one after
    the other, and the tables are one complete set whose manifest matches every file."""
    out = tmp_path / "out"
    sets = [
        ["keypoints:sapiens"],
        ["keypoints:sam3d-sim"],
        ["keypoints:sapiens", "keypoints:sam3d-sim"],
        ["a=keypoints:sapiens"],
    ]
    procs = []
    try:
        for models in sets:
            args = [
                "evaluate",
                base,
                *[a for m in models for a in ("--model", m)],
                "--out",
                out,
                "--no-progress",
                "--wait",
            ]
            procs.append(cli_process(*args))
        results = [(p.wait(timeout=300), p.communicate()[1]) for p in procs]
    finally:
        _kill(*procs)
    assert [code for code, _ in results] == [0] * len(sets), [err for _, err in results]
    manifest = _consistent(out)
    assert manifest["models"] in [
        [m.split("=")[0] if "=" in m else m.split(":")[1] for m in models] for models in sets
    ]


HOLDER = textwrap.dedent("""
    import sys, time
    from mvbench._lock import writer_lock

    folder, command, name = sys.argv[1:4]
    with writer_lock(folder, command, name=name):
        print("holding", flush=True)
        time.sleep(120)
""")


def _holder(folder: Path, command: str, name: str):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder), command, name],
        stdout=subprocess.PIPE,
        text=True,
        env=child_env(),
    )
    assert proc.stdout.readline().strip() == "holding"
    return proc


@pytest.mark.parametrize("command", ["triangulate", "predict", "import openpose", "distill train"])
def test_each_writing_command_takes_its_folder_lock(base, tmp_path, command):
    """While another process holds the writer lock of what a command writes, the command exits 2
    naming that process, and writes nothing."""
    cohort = copy_tree(base, tmp_path / "cohort")
    session = sorted(cohort.glob("*/*/session.toml"))[0].parent
    if command == "triangulate":
        folder, name, args = (
            session,
            ".mvbench.triangulate.lock",
            ["triangulate", session, "--source", "sapiens"],
        )
        where = f"the triangulations of {session}"
    elif command == "predict":
        (session / "rec01" / "videos").mkdir()
        (session / "rec01" / "videos" / "cam01.mp4").write_bytes(b"")
        import models_util as tm

        model = tm.peak_model(tmp_path / "peak.onnx", 17, (64, 48), "heatmap")
        folder, name = cohort, ".mvbench.predict-peak.lock"
        args = [
            "predict",
            cohort,
            "--model",
            f"onnx:{model}:layout=coco17",
            "--out-source",
            "peak",
            "--no-progress",
        ]
        where = f"keypoints/peak/ of {cohort}"
    elif command == "import openpose":
        openpose_folders(tmp_path / "op", ["cam01", "cam02", "cam03"])
        folder, name = tmp_path / "imported", ".mvbench.lock"
        args = [
            "import",
            "openpose",
            "--cameras-from",
            tmp_path / "op",
            "--calibration",
            session / "calibration.toml",
            "--out",
            folder,
        ]
        where = str(folder)
    else:
        run = tmp_path / "run"
        (tmp_path / "train.toml").write_text(
            f'[data]\ncohort = "{cohort}"\n[optim]\nsteps = 1\nwarmup_steps = 1\n'
        )
        folder, name = tmp_path, ".run.mvbench.lock"
        args = ["distill", "train", tmp_path / "train.toml", "--out", run, "--no-progress"]
        where = str(run)
    holder = _holder(folder, f"mvbench {command}", name)
    try:
        before = hashes(tmp_path, ignore=(str((folder / name).relative_to(tmp_path)),))
        code, err = cli(*args)
        assert code == 2, err
        (line,) = error_lines(err)
        assert f"another mvbench {command} (pid {holder.pid}) is writing {where}; wait for it" in line, line
        assert hashes(tmp_path, ignore=(str((folder / name).relative_to(tmp_path)),)) == before
    finally:
        _kill(holder)


def test_a_killed_holder_blocks_nobody(base, tmp_path):
    out = tmp_path / "out"
    holder = _holder(out, "mvbench evaluate", ".mvbench.lock")
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=30)
    assert (out / ".mvbench.lock").is_file()  # the file stays, its lock died with the process
    code, err = cli(*evaluate_args(base, out))
    assert code == 0, err
    _consistent(out)


LIVE_WRITER = textwrap.dedent("""
    import sys, time
    import mvbench.evaluate.outputs as outputs
    from mvbench.evaluate.harness import Evaluation

    outputs._finish = lambda stage, out: (print("staged", flush=True), time.sleep(120))  # complete, not moved yet
    ev = Evaluation(["m9"], [], [dict(model="m9", subject="s", session="x", recording="r", camera="c", problem="new")])
    outputs.write_outputs(sys.argv[1], ev)
""")


def test_a_set_a_live_run_is_staging_is_left_to_it(base, tmp_path):
    """`mvbench report` (which finishes sets that interrupted runs left) must not move the set a
    live evaluate is still writing; once that process is gone the set is finished as before."""
    out = tmp_path / "out"
    assert cli(*evaluate_args(base, out))[0] == 0
    tables = {k: v for k, v in hashes(out).items() if "/" not in k}
    writer = subprocess.Popen(
        [sys.executable, "-c", LIVE_WRITER, str(out)], stdout=subprocess.PIPE, text=True, env=child_env()
    )
    try:
        assert writer.stdout.readline().strip() == "staged"
        stage = out / f".tables.partial.{writer.pid}"
        assert (stage / "COMPLETE").is_file()
        code, err = cli("report", out, "--baseline", "sapiens", "--out", tmp_path / "report")
        assert code == 0, err
        assert stage.is_dir() and {k: v for k, v in hashes(out).items() if "/" not in k} == tables
    finally:
        _kill(writer)
    from mvbench.evaluate.outputs import recover_outputs

    recover_outputs(out)  # its writer is dead now: the complete set is moved in
    assert not stage.exists() and _consistent(out)["models"] == ["m9"]
