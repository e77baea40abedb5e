"""Cohort files: loading, study order, and one bad-input test per validation rule (API and CLI)."""

import numpy as np
import pytest

from mvbench import InputError, KeypointSet, load_cohort, read_keypoints, write_keypoints, write_rig
from mvbench.cli import main
from mvbench.cohort import validate_cohort
from mvbench.synth import SynthConfig, write_cohort


@pytest.fixture
def tiny(tmp_path):
    """A fresh, writable one-infant cohort: 1 session × 2 recordings × 10 frames × 2 cameras."""
    cfg = SynthConfig(subjects=1, train_subjects=1, recordings_per_session=2, frames=10, cameras=2, seed=3)
    return write_cohort(tmp_path / "cohort", cfg)


def test_loader_indexes_subjects_sessions_recordings(small_cohort):
    c = load_cohort(small_cohort.path)
    assert [s.name for s in c.subjects] == ["infant01", "infant02", "train01", "train02"]
    s = c.subject("infant01").sessions[0]
    assert (s.subject, s.name, s.fps, s.role) == ("infant01", "s1", 30.0, "heldout")
    assert s.cameras == ["cam01", "cam02", "cam03", "cam04"]
    assert [r.name for r in c.subject("infant01").recordings] == ["rec01", "rec02"]
    assert c.subject("infant01").earliest_recording.id == "infant01/s1/rec01"
    rec = c.subject("infant01").earliest_recording
    assert rec.sources() == ["sam3d-sim", "sapiens"]
    assert rec.load("sapiens", "cam02").keypoints.shape == (120, 308, 3)
    t = c.subject("train01").sessions[0]
    assert t.cameras == ["cam01"] and t.role == "train" and t.recordings[0].sources() == ["sapiens"]
    assert s.rig().names == s.cameras
    assert len(c.recordings) == 8 and len(c.sessions) == 4


def test_study_order_is_by_session_date(tmp_path):
    cfg = SynthConfig(
        subjects=1, train_subjects=0, sessions_per_subject=2, recordings_per_session=1, frames=3, cameras=2
    )
    c = write_cohort(tmp_path / "c", cfg)
    # make s2 the earlier session: the order follows the dates, not the names
    for name, date in (("s1", "2024-06-01"), ("s2", "2024-05-01")):
        p = c.path / "infant01" / name / "session.toml"
        p.write_text(p.read_text().replace(p.read_text().split("date = ")[1].split("\n")[0], f'"{date}"'))
    c = load_cohort(c.path)
    assert [s.name for s in c.subject("infant01").sessions] == ["s2", "s1"]
    assert c.subject("infant01").earliest_recording.id == "infant01/s2/rec01"


def _only(problems):
    assert len(problems) == 1, problems
    return problems[0]


def _cli_fails_naming(cohort, path, capsys):
    capsys.readouterr()
    assert main(["validate", str(cohort.path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert any(line.startswith(str(path)) for line in err), err
    assert "Traceback" not in "\n".join(err)


def test_valid_cohort_has_no_problems(tiny, capsys):
    assert validate_cohort(tiny) == []
    assert main(["validate", str(tiny.path)]) == 0
    assert "OK" in capsys.readouterr().out


def test_missing_calibration(tiny, capsys):
    path = tiny.path / "infant01" / "s1" / "calibration.toml"
    path.unlink()
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(path) and "not found" in p.problem
    _cli_fails_naming(tiny, path, capsys)


def test_calibration_lacking_a_camera(tiny, capsys):
    session = tiny.sessions[0]
    path = session.calibration_path
    write_rig(session.rig().subset(["cam01"]), path)
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(path) and "cam02" in p.problem
    _cli_fails_naming(tiny, path, capsys)


def test_camera_without_keypoint_file(tiny, capsys):
    rec = tiny.recordings[0]
    path = rec.keypoint_path("sapiens", "cam02")
    path.unlink()
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(path) and "cam02" in p.problem and "sapiens" in p.problem
    _cli_fails_naming(tiny, path, capsys)


def test_layout_mismatch(tiny, capsys):
    rec = tiny.recordings[0]
    path = rec.keypoint_path("sapiens", "cam02")
    kp = read_keypoints(path)
    write_keypoints(path, KeypointSet(kp.keypoints[:, :70], kp.frame_index, "mhr70"))
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(rec.path / "keypoints" / "sapiens") and "layout mismatch" in p.problem
    _cli_fails_naming(tiny, rec.path / "keypoints" / "sapiens", capsys)


def test_frame_index_not_increasing(tiny, capsys):
    path = tiny.recordings[1].keypoint_path("sam3d-sim", "cam01")
    kp = read_keypoints(path)
    kp.frame_index[5] = kp.frame_index[4]
    write_keypoints(path, kp, check=False)
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(path) and "not strictly increasing" in p.problem
    _cli_fails_naming(tiny, path, capsys)


def test_nan_confidence_on_finite_coordinates(tiny, capsys):
    path = tiny.recordings[0].keypoint_path("sapiens", "cam01")
    kp = read_keypoints(path)
    finite = np.argwhere(np.isfinite(kp.keypoints[..., 0]))[0]
    kp.keypoints[finite[0], finite[1], 2] = np.nan
    write_keypoints(path, kp, check=False)
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(path) and "NaN confidence" in p.problem
    _cli_fails_naming(tiny, path, capsys)


def test_unreadable_npz(tiny, capsys):
    path = tiny.recordings[0].keypoint_path("sapiens", "cam01")
    path.write_bytes(path.read_bytes()[:100])  # truncated
    p = _only(validate_cohort(load_cohort(tiny.path)))
    assert p.path == str(path) and "unreadable" in p.problem
    _cli_fails_naming(tiny, path, capsys)


def test_several_problems_are_all_reported(tiny):
    tiny.recordings[0].keypoint_path("sapiens", "cam01").write_bytes(b"junk")
    tiny.recordings[1].keypoint_path("sapiens", "cam02").unlink()
    assert len(validate_cohort(load_cohort(tiny.path))) == 2


def test_bad_cohort_directories(tmp_path, capsys):
    with pytest.raises(InputError, match="not found"):
        load_cohort(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="session.toml"):
        load_cohort(tmp_path / "empty")
    bad = tmp_path / "bad" / "a" / "s1"
    bad.mkdir(parents=True)
    (bad / "session.toml").write_text("subject = 'a'\n")
    with pytest.raises(InputError, match="cameras") as exc:
        load_cohort(tmp_path / "bad")
    assert exc.value.path == str(bad / "session.toml")
    capsys.readouterr()
    assert main(["validate", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad / "session.toml") in err[0]


def test_session_rig_rereads_a_same_size_rewrite_with_its_mtime_restored(tiny):
    import os

    session = load_cohort(tiny.path).sessions[0]
    path = session.calibration_path
    fx = session.rig().cameras[0].K[0, 0]
    st = path.stat()
    text = path.read_text()
    old = repr(float(fx))
    assert old in text and old[-1] != "7"
    path.write_text(text.replace(old, old[:-1] + "7", 1))  # same size, one digit changed
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))  # as cp -p / rsync -t leave it
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    assert session.rig().cameras[0].K[0, 0] != fx
