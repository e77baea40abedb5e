"""The CLI's conventions: --version, -h, --debug anywhere, shell completion, help at 80 columns,
the cohort's mvbench.toml defaults, the compile line, one line per step when not a terminal."""

import io
import os
import shutil
import subprocess
import sys
from contextlib import redirect_stdout
from pathlib import Path

import pandas as pd
import pytest

import mvbench
from mvbench import write_rig
from mvbench.cli import command, main, split_debug

SCRIPT = shutil.which("mvbench", path=str(Path(sys.executable).parent))


def _help(args):
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(args)
    return code, buf.getvalue()


def _commands(cmd, path=()):
    yield list(path)
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, (*path, name))


def test_version_and_short_help(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"mvbench {mvbench.__version__}\n"
    for path in (["evaluate"], ["import", "openpose"], []):
        code_h, short = _help([*path, "-h"])
        code_long, long = _help([*path, "--help"])
        assert code_h == code_long == 0 and short == long and short.startswith("Usage: mvbench")


@pytest.mark.skipif(SCRIPT is None, reason="the mvbench console script is not installed beside this Python")
def test_the_console_script_answers_version_and_h():
    for args, want in ((["--version"], f"mvbench {mvbench.__version__}"), (["-h"], "Usage: mvbench")):
        run = subprocess.run([SCRIPT, *args], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0 and run.stdout.startswith(want), run.stderr


def test_debug_is_accepted_after_the_subcommand(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    assert main(["triangulate", str(missing)]) == 2
    plain = capsys.readouterr().err
    assert plain.strip() == f"mvbench: error: {missing}: not a directory"  # one line, no traceback
    for args in (["--debug", "triangulate", str(missing)], ["triangulate", str(missing), "--debug"]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "Traceback (most recent call last)" in err and err.rstrip().endswith(plain.strip())
    assert split_debug(["evaluate", "c", "--debug", "--", "--debug"]) == (
        ["--debug", "evaluate", "c", "--", "--debug"],
        True,
    )  # after "--" it is an argument


def test_help_fits_80_columns_flags_take_no_value_and_model_lists_every_kind(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    for path in _commands(command()):
        code, text = _help([*path, "-h"])
        assert code == 0, path
        assert "<bool>" not in text, path
        options = [ln.split() for ln in text.splitlines() if ln.lstrip().startswith("--")]
        assert not [o for o in options if len(o) > 1 and o[1].startswith("<")], path  # Typer's "<list[str]>"
        wide = [line for line in text.splitlines() if len(line) > 80]
        assert not wide, (path, wide)
    for cmd in ("evaluate", "overlay"):
        text = " ".join(_help([cmd, "-h"])[1].split())
        for kind in (
            "keypoints:SOURCE",
            "trc:PATTERN",
            "onnx:PATH",
            "torch:PATH",
            "module:pkg.mod:factory",
            "a checkpoint path",
            "an entry-point name",
            "relative to each recording folder",
        ):
            assert kind in text, (cmd, kind)
    text = _help(["evaluate", "-h"])[1]
    assert "  --refine  " in text and "  --progress / --no-progress  " in text  # no value after a flag


@pytest.mark.skipif(
    SCRIPT is None or shutil.which("bash") is None, reason="needs bash and the console script"
)
def test_shell_completion_hook(tmp_path):
    env = dict(os.environ, PATH=f"{Path(SCRIPT).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    script = subprocess.run(
        [SCRIPT], env={**env, "_MVBENCH_COMPLETE": "source_bash"}, capture_output=True, text=True, timeout=120
    )
    assert script.returncode == 0 and "complete -o default -F _mvbench_completion mvbench" in script.stdout
    (tmp_path / "complete.sh").write_text(script.stdout)
    probe = (
        "source complete.sh; COMP_WORDS=(mvbench tri); COMP_CWORD=1; _mvbench_completion mvbench; "
        'echo "${COMPREPLY[@]}"; COMP_WORDS=(mvbench evaluate --refe); COMP_CWORD=2; '
        '_mvbench_completion mvbench; echo "${COMPREPLY[@]}"'
    )
    got = subprocess.run(
        ["bash", "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
    )
    assert got.stdout.split("\n")[:2] == ["triangulate", "--reference"], got.stderr


# ---- the cohort's mvbench.toml ------------------------------------------------------------------------


@pytest.fixture
def cohort(small_cohort, tmp_path):
    """A copy of the small cohort (its reference source renamed "openpose", as Pose2Sim's users have it)."""
    root = tmp_path / "cohort"
    shutil.copytree(small_cohort.path, root)
    for folder in root.glob("*/*/*/keypoints/sapiens"):
        folder.rename(folder.with_name("openpose"))
    return root


def test_settings_file_is_checked(tmp_path):
    from mvbench.errors import InputError
    from mvbench.settings import Settings, find_settings, read_settings

    assert find_settings(tmp_path) == Settings()
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "mvbench.toml").write_text('reference = "openpose"\nbaseline = "base"\n')
    found = find_settings(tmp_path / "a" / "b")  # the nearest one above
    assert found.path == tmp_path / "mvbench.toml" and found.get("source") == "openpose"
    assert found.origin("source") == "reference" and found.get("subject") is None
    for text, said in (
        ('refrence = "x"', "unknown key 'refrence'"),
        ("reference = 3", "non-empty string"),
        ('source = "../x"', "plain name"),
        ('subject = "tallest"', "tallest"),
        ("x = [", "TOML"),
    ):
        (tmp_path / "bad.toml").write_text(text)
        with pytest.raises(InputError, match=said) as exc:
            read_settings(tmp_path / "bad.toml")
        assert "bad.toml" in str(exc.value)


def test_mvbench_toml_sets_the_reference_once(cohort, tmp_path, capsys):
    common = ["--model", "keypoints:sam3d-sim", "--no-progress"]
    assert (
        main(["evaluate", str(cohort), *common, "--out", str(tmp_path / "e0")]) == 2
    )  # the default: sapiens
    assert "--reference 'sapiens' is a keypoint source of no recording" in capsys.readouterr().err
    # the study folder's file: found from the cohort, its sessions and recordings, and the results beside it
    (tmp_path / "mvbench.toml").write_text('reference = "openpose"\nbaseline = "sam3d-sim"\n')
    assert (
        main(
            ["evaluate", str(cohort), *common, "--model", "keypoints:openpose", "--out", str(tmp_path / "e1")]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert f"reference: openpose (reference in {tmp_path / 'mvbench.toml'})" in err
    assert "cameras skipped" not in err  # the training sessions: rows in problems.csv, no warning
    assert (
        pd.read_csv(tmp_path / "e1" / "problems.csv").problem.str.contains("a training session")
    ).sum() == 2
    # the option wins
    assert (
        main(["evaluate", str(cohort), *common, "--reference", "sapiens", "--out", str(tmp_path / "e2")]) == 2
    )
    # triangulate and export take the source from it, report the baseline
    session = next(cohort.glob("infant01/*"))
    assert main(["triangulate", str(session)]) == 0
    assert (next(session.glob("rec*")) / "triangulated" / "openpose.npz").is_file()
    assert main(["report", str(tmp_path / "e1"), "--out", str(tmp_path / "report")]) == 0
    index = (tmp_path / "report" / "index.md").read_text()
    assert "Baseline: **sam3d-sim**" in index and "*openpose: no slope plot" in index


def test_unmatched_model_specs_exit_2_naming_them(cohort, tmp_path, capsys):
    (cohort / "mvbench.toml").write_text('reference = "openpose"\n')
    for spec, said in (
        (
            "trc:pose-3d/*.trc",
            "the pattern 'pose-3d/*.trc' (relative to each recording folder) "
            "matches no file in any of the 4 recording(s); searched e.g. ",
        ),
        ("keypoints:nosuch", "--model keypoints:nosuch: 'nosuch' is a keypoint source of no recording"),
    ):
        assert (
            main(["evaluate", str(cohort), "--model", spec, "--out", str(tmp_path / "o"), "--no-progress"])
            == 2
        )
        (line,) = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("mvbench:")]
        assert said in line, line
        if spec.startswith("trc:"):
            assert line.endswith("/rec01/pose-3d/*.trc")
    assert not (tmp_path / "o").exists()


def test_mvbench_toml_subject_fills_sessions_without_their_own():
    from mvbench.cohort import Session
    from mvbench.settings import fill_subject_rule

    own = Session("a", "s1", Path("a/s1"), None, 30.0, ["c"], "calibration.toml", subject_rule="largest")
    bare = Session("b", "s1", Path("b/s1"), None, 30.0, ["c"], "calibration.toml")
    fill_subject_rule([own, bare], "track:2")
    assert own.subject_rule == "largest" and bare.subject_rule == "track:2"


# ---- progress and log lines ---------------------------------------------------------------------------


def test_cold_kernel_cache_is_seen_without_compiling(tmp_path):
    """A fresh numba cache folder: every kernel family is cold, and looking compiles nothing."""
    code = (
        "import time; t = time.perf_counter(); from mvbench.cli._kernels import cold_kernels; "
        "print(cold_kernels(('triangulation', 'scores', 'people')), round(time.perf_counter() - t))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code],
        env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    cold, seconds = run.stdout.rsplit(" ", 1)
    assert cold == "['triangulation', 'scores', 'people']", run.stderr
    assert int(seconds) < 15  # compiling would take ~40 s or more
    assert not list(tmp_path.rglob("*.nbc"))  # nothing compiled, nothing saved


def test_compile_line_is_said_when_cold(monkeypatch, capsys):
    from mvbench.cli import _kernels

    monkeypatch.setattr(_kernels, "cold_kernels", lambda kinds: list(kinds))
    assert _kernels.announce_compile(["triangulation"]) is True
    assert capsys.readouterr().err == f"{_kernels.COMPILE_NOTE} [triangulation]\n"
    monkeypatch.setattr(_kernels, "cold_kernels", lambda kinds: [])
    assert _kernels.announce_compile(["triangulation"]) is False and capsys.readouterr().err == ""


def test_piped_log_lines_are_not_wrapped_and_steps_are_lines():
    from mvbench.cli._progress import console, steps

    long = "a sentence of the demo's log that is much longer than eighty columns, " * 3
    buf = io.StringIO()
    with redirect_stdout(buf):
        console().print(long)
    assert buf.getvalue() == long + "\n"
    out = io.StringIO()
    with steps("overlay", 3, stream=out) as step:
        for f in (0, 10, 20):
            step(f"frame {f}")
    assert out.getvalue().splitlines() == [
        "overlay: 1/3 frame 0",
        "overlay: 2/3 frame 10",
        "overlay: 3/3 frame 20",
    ]


# ---- from video to results ----------------------------------------------------------------------------


def test_videos_without_2d_point_to_mvbench_predict(tmp_path, capsys):
    from helpers import make_rig

    rig = make_rig(2, seed=5)
    session = tmp_path / "cohort" / "infant01" / "s1"
    (session / "rec01" / "videos").mkdir(parents=True)
    (session / "session.toml").write_text(
        f'subject = "infant01"\nsession = "s1"\nfps = 30.0\ncameras = ["{rig.names[0]}", "{rig.names[1]}"]\n'
    )
    write_rig(rig, session / "calibration.toml")
    for name in rig.names:
        (session / "rec01" / "videos" / f"{name}.mp4").write_bytes(b"")
    trial = tmp_path / "p2s" / "Trial_1"
    (trial / "videos").mkdir(parents=True)
    (trial / "videos" / "cam01.mp4").write_bytes(b"")
    for args in (
        ["triangulate", str(session)],
        ["evaluate", str(tmp_path / "cohort"), "--model", "keypoints:sapiens", "--out", str(tmp_path / "o")],
        ["import", "pose2sim", str(trial), "--out", str(tmp_path / "c2")],
    ):
        assert main(args) == 2, args
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert "mvbench predict COHORT --model onnx:PATH|torch:PATH|module:pkg.mod:factory" in line, line
        assert "docs/models.md" in line and "RTMPose" in line
