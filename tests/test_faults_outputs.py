"""Output paths checked before any work, for every command that writes (issue 32, "Output paths").

Each command's output option is given a path it cannot or must not write: an existing file where a
folder is written (or a folder where a file is), a path under a file, a place under ``/proc``, a
symbolic link loop, a folder on a read-only mount, one of the command's own inputs. Every case must
exit 2 with one line naming the path and the option, never "internal error", and leave every file
(and folder) of the project as it was.

The tests run as root, for whom file modes are no obstacle: "not writable" is made real by a
read-only bind mount in a child process's own mount namespace (``unshare -m``; skipped where the
machine does not allow it) and by ``/proc``, where nothing can be created.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from faults_util import (
    anipose_project,
    can_mount_readonly,
    cli,
    copy_tree,
    error_lines,
    hashes,
    openpose_folders,
    pose2sim_trial,
    run_readonly,
    write_tiny_cohort,
)

HERE = Path(__file__).parent


def snapshot(root: Path) -> tuple:
    """Every file's digest and every folder under ``root``: a refused command changes neither."""
    dirs = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_dir())
    return hashes(root), dirs


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A tiny cohort with a triangulated recording, an evaluate result, OpenPose folders, an
    anipose project, a Pose2Sim trial, a trainer config, a plain file and a symbolic link loop."""
    root = tmp_path_factory.mktemp("outputs")
    cohort = write_tiny_cohort(root / "cohort")
    rec = sorted(cohort.glob("*/*/rec01"))[0]
    assert cli("triangulate", rec, "--source", "sapiens")[0] == 0
    assert (
        cli("evaluate", cohort, "--model", "keypoints:sapiens", "--out", root / "results", "--no-progress")[0]
        == 0
    )
    from mvbench import read_rig

    rig = read_rig(rec.parent / "calibration.toml")
    openpose_folders(root / "openpose", rig.names)
    anipose_project(root / "anipose", rig)
    pose2sim_trial(root / "pose2sim" / "T00", rig)
    (root / "train.toml").write_text(f'[data]\ncohort = "{cohort}"\n[optim]\nsteps = 1\nwarmup_steps = 1\n')
    (root / "afile").write_text("a file, not a folder\n")
    (root / "loop_a").symlink_to(root / "loop_b")
    (root / "loop_b").symlink_to(root / "loop_a")
    return dict(root=root, cohort=cohort, rec=rec, calibration=rec.parent / "calibration.toml")


# command → (its arguments with OUT for the output path, the option named, kind written, its inputs)
COMMANDS = {
    "evaluate": (
        lambda p, out: [
            "evaluate",
            p["cohort"],
            "--model",
            "keypoints:sapiens",
            "--out",
            out,
            "--no-progress",
        ],
        "--out",
        "dir",
        lambda p: [p["cohort"]],
    ),
    "report": (
        lambda p, out: ["report", p["root"] / "results", "--baseline", "sapiens", "--out", out],
        "--out",
        "dir",
        None,
    ),
    "export": (
        lambda p, out: ["export", p["rec"], "--source", "sapiens", "--out", out],
        "--out",
        "file",
        lambda p: [p["rec"] / "triangulated" / "sapiens.npz", p["calibration"]],
    ),
    "overlay": (
        lambda p, out: ["overlay", p["rec"], "--frames", "0", "--out", out],
        "--out",
        "dir",
        lambda p: [p["rec"]],
    ),
    "synth": (
        lambda p, out: [
            "synth",
            out,
            "--subjects",
            "1",
            "--train-subjects",
            "0",
            "--frames",
            "5",
            "--cameras",
            "2",
            "--no-board-videos",
        ],
        "COHORT",
        "dir",
        None,
    ),
    "import openpose": (
        lambda p, out: [
            "import",
            "openpose",
            "--cameras-from",
            p["root"] / "openpose",
            "--calibration",
            p["calibration"],
            "--out",
            out,
        ],
        "--out",
        "dir",
        lambda p: [p["root"] / "openpose"],
    ),
    "import anipose": (
        lambda p, out: ["import", "anipose", p["root"] / "anipose", "--out", out],
        "--out",
        "dir",
        lambda p: [p["root"] / "anipose"],
    ),
    "import pose2sim": (
        lambda p, out: ["import", "pose2sim", p["root"] / "pose2sim" / "T00", "--out", out],
        "--out",
        "dir",
        lambda p: [p["root"] / "pose2sim" / "T00"],
    ),
    "distill sweep": (
        lambda p, out: ["distill", "sweep", p["root"] / "train.toml", "--out", out, "--no-progress"],
        "--out",
        "dir",
        None,
    ),
    "distill train": (
        lambda p, out: ["distill", "train", p["root"] / "train.toml", "--out", out, "--no-progress"],
        "--out",
        "dir",
        None,
    ),
    "distill teach": (
        lambda p, out: [
            "distill",
            "teach",
            p["cohort"],
            "--pose",
            "onnx:pose.onnx",
            "--depth",
            "onnx:depth.onnx",
            "--normals",
            "onnx:normals.onnx",
            "--seg",
            "onnx:seg.onnx",
            "--out",
            out,
        ],
        "--out",
        "dir",
        None,
    ),
}


def _expect(case: str, option: str, kind: str, out: Path, project: dict) -> str:
    """The start of the one error line each case must give."""
    want = "folder" if kind == "dir" else "file"
    return {
        "wrong_kind": f"{out}: {option} is a file; give a folder"
        if kind == "dir"
        else f"{out}: {option} is a folder; give a file name",
        "under_a_file": f"{out}: {option}: {project['root'] / 'afile'} is a file, not a folder",
        "proc": f"{out}: {option} is not writable (cannot create files in /proc",
        "loop": f"{out}: {option} is a symbolic link loop; give a real {want}",
        "input": f"{out}: {option} is an input of this command",
    }[case]


def _out_for(case: str, kind: str, project: dict, command: str) -> Path:
    root = project["root"]
    if case == "wrong_kind":
        return root / "afile" if kind == "dir" else root / "openpose"
    if case == "under_a_file":
        return root / "afile" / ("out" if kind == "dir" else "out.trc")
    if case == "proc":
        return Path("/proc/mvbench-nowhere") / ("out" if kind == "dir" else "out.trc")
    if case == "loop":
        return root / "loop_a"
    return COMMANDS[command][3](project)[0]  # "input"


CASES = [
    (command, case)
    for command in COMMANDS
    for case in ("wrong_kind", "under_a_file", "proc", "loop", "input")
    if case != "input" or COMMANDS[command][3] is not None
]


@pytest.mark.parametrize("command, case", CASES, ids=[f"{c}-{k}" for c, k in CASES])
def test_output_refused_before_any_work(project, command, case):
    args, option, kind, _ = COMMANDS[command]
    out = _out_for(case, kind, project, command)
    before = snapshot(project["root"])
    code, err = cli(*args(project, out))
    assert code == 2, err
    (line,) = error_lines(err)
    assert line.startswith(f"mvbench: error: {_expect(case, option, kind, out, project)}"), line
    assert "internal error" not in err and "Traceback" not in err
    assert snapshot(project["root"]) == before


def test_export_onto_its_own_input_keeps_the_triangulation(project):
    """Data lost: `export --out` naming its own input triangulation overwrote it with CSV, exit 0."""
    tri = project["rec"] / "triangulated" / "sapiens.npz"
    digest = hashes(tri.parent)
    code, err = cli("export", project["rec"], "--source", "sapiens", "--format", "csv", "--out", tri)
    assert code == 2
    assert error_lines(err) == [
        f"mvbench: error: {tri}: --out is an input of this command ({tri}): writing it would "
        f"destroy what is read; give another file"
    ]
    assert hashes(tri.parent) == digest
    from mvbench.triangulation import read_triangulation

    assert read_triangulation(tri)[0].points.ndim == 3  # still the triangulation


def test_triangulate_into_a_file_named_triangulated(project, tmp_path):
    rec = copy_tree(project["rec"].parent, tmp_path / "s1") / project["rec"].name
    import shutil

    shutil.rmtree(rec / "triangulated")
    (rec / "triangulated").write_text("not a folder\n")
    before = snapshot(tmp_path)
    code, err = cli("triangulate", rec, "--source", "sapiens")
    assert code == 2
    assert error_lines(err) == [
        f"mvbench: error: {rec / 'triangulated'}: the output folder is a file; give a folder "
        f"(the command writes several files in it)"
    ]
    assert snapshot(tmp_path) == before


READONLY_SCRIPT = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {tests!r})
    from faults_util import cli
    print(json.dumps([cli(*args) for args in json.loads(sys.argv[1])]))
""")


@pytest.mark.skipif(not can_mount_readonly(), reason="needs unshare -m and mount (a read-only bind mount)")
def test_outputs_on_a_read_only_mount(project, tmp_path):
    """A real read-only folder (a bind mount, in the child's own mount namespace): every command's
    output below it, and triangulate's own triangulated/ in a read-only cohort, exit 2 naming it."""
    ro = tmp_path / "ro"
    ro.mkdir()
    cohort = copy_tree(project["cohort"], tmp_path / "cohort")  # read-only too: triangulate writes into it
    rec = sorted(cohort.glob("*/*/rec01"))[0]
    runs, expected = [], []
    for command, (args, option, kind, _) in COMMANDS.items():
        out = ro / ("out.trc" if kind == "file" else "out")
        runs.append([str(a) for a in args(project, out)])
        expected.append(
            f"mvbench: error: {out}: {option} is not writable (cannot create files in {ro}: "
            f"Read-only file system)"
        )
    runs.append(["triangulate", str(rec), "--source", "sapiens", "--force"])
    expected.append(
        f"mvbench: error: {rec / 'triangulated'}: the output folder is not writable (cannot create files "
        f"in it: Read-only file system)"
    )
    before, before_cohort = snapshot(project["root"]), snapshot(cohort)
    done = run_readonly([ro, cohort], READONLY_SCRIPT.format(tests=str(HERE)), json.dumps(runs), timeout=600)
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout.strip().splitlines()[-1])
    for (code, err), want, args in zip(results, expected, runs):
        assert code == 2, (args, err)
        assert error_lines(err) == [want], (args, err)
    assert snapshot(project["root"]) == before and snapshot(cohort) == before_cohort


def test_overlay_mp4_onto_a_folder(project, tmp_path):
    """`--mp4`'s video (OUT/<recording>_frames<A>-<B>.mp4) where a folder of that name is."""
    out = tmp_path / "ov"
    stem = "_".join(project["rec"].relative_to(project["cohort"]).parts)
    (out / f"{stem}_frames0-10.mp4").mkdir(parents=True)
    before = snapshot(tmp_path)
    code, err = cli("overlay", project["rec"], "--frames", "0,10", "--out", out, "--mp4")
    assert code == 2
    assert error_lines(err) == [
        f"mvbench: error: {out / f'{stem}_frames0-10.mp4'}: --mp4 is a folder; give a file name"
    ]
    assert snapshot(tmp_path) == before
