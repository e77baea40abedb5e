"""`mvbench.progress`: the library reports its loops to a `Progress` it is given and draws nothing
itself; the command line's Rich bars show the same lines as before."""

from __future__ import annotations

import contextlib

import pytest

from mvbench.progress import SILENT, Callback, Progress, as_progress

BAR = "━"  # Rich's bar glyph


class Recorder:
    """A `Progress` that keeps every call: ``("task", description, total, completed)``,
    ``("advance", n, note)``, ``("close", description)``."""

    def __init__(self):
        self.calls = []

    @contextlib.contextmanager
    def task(self, description, total, *, completed=0):
        self.calls.append(("task", description, total, completed))
        yield self
        self.calls.append(("close", description))

    def advance(self, n=1, *, note=""):
        self.calls.append(("advance", n, note))

    def advanced(self) -> int:
        return sum(c[1] for c in self.calls if c[0] == "advance")


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    """Two held-out infants (three cameras, one recording each) and two single-camera training infants."""
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("progress") / "cohort"
    write_cohort(
        path,
        SynthConfig(subjects=2, train_subjects=2, frames=60, cameras=3, recordings_per_session=1, seed=3),
        overwrite=True,
    )
    return path


def test_silent_callback_and_the_former_flags():
    with SILENT.task("anything", 3) as task:
        task.advance()
        task.advance(2, note="x")
    seen = []
    with Callback(lambda *a: seen.append(a)).task("distill", 5, completed=2) as task:
        task.advance(note="loss 1")
        task.advance(2)
    assert seen == [("distill", 3, 5, "loss 1"), ("distill", 5, 5, "")]
    assert isinstance(Recorder(), Progress) and isinstance(SILENT, Progress)
    assert as_progress(None) is SILENT and as_progress(False) is SILENT
    rec = Recorder()
    assert as_progress(rec) is rec
    with pytest.raises(TypeError, match="draw no bars"):
        as_progress(True)
    with pytest.raises(TypeError, match="task method"):
        as_progress(print)


def test_evaluation_reports_one_advance_per_recording(cohort, tmp_path, capsys):
    from mvbench.evaluate import run_evaluation

    rec = Recorder()
    ev = run_evaluation(cohort, ["keypoints:sapiens"], tmp_path / "a", progress=rec, warn=lambda _: None)
    assert len(ev.outcomes) == 2  # the training sessions (one camera) are not scored
    assert rec.calls == [
        ("task", "evaluating", 2, 0),
        ("advance", 1, ""),
        ("advance", 1, ""),
        ("close", "evaluating"),
    ]
    capsys.readouterr()
    again = run_evaluation(cohort, ["keypoints:sapiens"], tmp_path / "b", warn=lambda _: None)  # SILENT
    assert len(again.outcomes) == 2
    printed = capsys.readouterr()
    assert BAR not in printed.out + printed.err and "evaluating" not in printed.out + printed.err
    assert (tmp_path / "a" / "per_infant.csv").read_text() == (tmp_path / "b" / "per_infant.csv").read_text()


def test_evaluate_command_draws_the_bar_on_stderr(cohort, tmp_path):
    from faults_util import cli_output

    code, out, err = cli_output("evaluate", cohort, "--model", "keypoints:sapiens", "--out", tmp_path / "a")
    assert code == 0
    # piped, Rich prints the finished bar once
    (line,) = [ln for ln in err.splitlines() if BAR in ln]
    assert line.startswith("evaluating ") and line.split(BAR)[-1].split() == ["2/2", "0:00:00"]
    assert BAR not in out
    code, out, err = cli_output(
        "evaluate", cohort, "--model", "keypoints:sapiens", "--out", tmp_path / "b", "--no-progress"
    )
    assert code == 0 and BAR not in out + err


def _tiny_config(cohort, steps: int, progress: bool = True):
    from distill.demo import demo_config

    return demo_config(
        cohort,
        data={"crop_hw": [32, 24], "mesh_spacing_mm": 30.0},
        optim={"batch_size": 2, "steps": steps, "warmup_steps": 1, "lr": 1e-3},
        features={"token_dim": 32, "hidden": 32},
        train={"val_every": 2, "val_batches": 1, "log_every": 1, "ckpt_every": 2, "progress": progress},
    )


def test_training_reports_every_step_and_a_resume_starts_where_it_stopped(cohort, tmp_path, capsys):
    from distill.train import RunPolicy, train

    run = tmp_path / "run"
    rec = Recorder()
    result = train(_tiny_config(cohort, 2), run, progress=rec)
    assert result.step == 2
    assert rec.calls[0] == ("task", "distill", 2, 0) and rec.calls[-1] == ("close", "distill")
    notes = [c[2] for c in rec.calls if c[0] == "advance"]
    assert rec.advanced() == 2 and len(notes) == 2
    assert notes[-1] == f"loss {result.train_terms['total']:.4g} val {result.val_terms['total']:.4g}"
    capsys.readouterr()
    # cfg.train.progress = true asks the command line for a bar; the library still draws none
    resumed = train(_tiny_config(cohort, 3), run, policy=RunPolicy(resume=True))
    printed = capsys.readouterr()
    assert resumed.step == 3
    assert BAR not in printed.out + printed.err and "distill" not in printed.out + printed.err
    rec = Recorder()
    train(_tiny_config(cohort, 4), run, policy=RunPolicy(resume=True), progress=rec)
    assert rec.calls[0] == ("task", "distill", 4, 3) and rec.advanced() == 1


def test_distill_train_command_draws_the_bar_on_stdout(cohort, tmp_path):
    from distill.config import dump_config
    from faults_util import cli_output

    path = tmp_path / "tiny.toml"
    path.write_text(dump_config(_tiny_config(cohort, 2).absolute()))
    code, out, err = cli_output("distill", "train", path, "--out", tmp_path / "run")
    assert code == 0, err
    (line,) = [ln for ln in out.splitlines() if BAR in ln]  # piped: the finished bar, once
    words = line.split(BAR)[-1].split()
    assert line.startswith("distill ") and words[:3] == ["2/2", "0:00:00", "loss"] and words[4] == "val"
    path.write_text(dump_config(_tiny_config(cohort, 2, progress=False).absolute()))
    code, out, err = cli_output("distill", "train", path, "--out", tmp_path / "run2")
    assert code == 0 and BAR not in out + err
