"""Broken cohort trees: each a real folder layout on disk. Nothing is silently dropped, merged or read
from outside its place: `mvbench validate` and `mvbench evaluate` refuse with one line naming the
session.toml and the fix, and an existing result is left untouched."""

from __future__ import annotations

import pytest
import tomli_w

from faults_util import cli, copy_tree, error_lines, evaluate_args, hashes, write_tiny_cohort
from mvbench.io import load_toml


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """A tiny cohort and an evaluation of it (copied by each test, never modified)."""
    root = tmp_path_factory.mktemp("cohort_faults")
    cohort = write_tiny_cohort(root / "cohort")
    assert cli(*evaluate_args(cohort, root / "out"))[0] == 0
    return cohort, root / "out"


def _session_toml(cohort, i=1):
    return sorted(cohort.glob("*/*/session.toml"))[i]


def _edit(path, **changes):
    doc = load_toml(path)
    doc.update(changes)
    path.write_text(tomli_w.dumps(doc))


def _refused_everywhere(cohort, out, phrase, where):
    before = hashes(out)
    for args in (("validate", cohort), evaluate_args(cohort, out)):
        code, err = cli(*args)
        assert code == 2 and "Traceback" not in err, err
        lines = [ln for ln in err.splitlines() if phrase in ln]
        assert lines and str(where) in lines[0], err
    assert hashes(out) == before


def test_worst_5_session_without_toml_is_an_error(scored, tmp_path):
    """Worst #5: a session folder without session.toml vanished from validate and evaluate."""
    cohort, out0 = scored
    cohort, out = copy_tree(cohort, tmp_path / "c"), copy_tree(out0, tmp_path / "out")
    toml = _session_toml(cohort)
    toml.unlink()
    _refused_everywhere(cohort, out, "holds recordings but no session.toml", toml)


def test_worst_5_duplicate_subject_session_claim(scored, tmp_path):
    """Worst #5: two folders claiming one subject/session were merged into one infant."""
    cohort, out0 = scored
    cohort, out = copy_tree(cohort, tmp_path / "c"), copy_tree(out0, tmp_path / "out")
    first, second = _session_toml(cohort, 0), _session_toml(cohort, 1)
    _edit(second, subject="infant01", session="s1")
    _refused_everywhere(cohort, out, f"claims subject 'infant01' session 's1', as {first} does", second)


@pytest.mark.parametrize(
    "cams, phrase",
    [
        (["cam01", "../sam3d-sim/cam02", "cam03"], "camera name '../sam3d-sim/cam02' must be a plain name"),
        (["cam01", "cam01", "cam03"], "'cameras' lists cam01 more than once"),
        ([], "'cameras' must be a non-empty list"),
    ],
)
def test_worst_5_camera_names_that_escape_or_repeat(scored, tmp_path, cams, phrase):
    """Worst #5: a camera named ../sam3d-sim/cam02 read another source's file."""
    cohort, out0 = scored
    cohort, out = copy_tree(cohort, tmp_path / "c"), copy_tree(out0, tmp_path / "out")
    toml = _session_toml(cohort)
    _edit(toml, cameras=cams)
    _refused_everywhere(cohort, out, phrase, toml)


@pytest.mark.parametrize(
    "changes, phrase",
    [
        (dict(calibration="../../infant01/s1/calibration.toml"), "points outside the session folder"),
        (dict(fps=-30), "'fps' must be a positive number"),
        (dict(fps="thirty"), "'fps' must be a positive number"),
        (dict(subject="a/b"), "subject name 'a/b' must be a plain name"),
    ],
)
def test_bad_session_fields(scored, tmp_path, changes, phrase):
    cohort, out0 = scored
    cohort, out = copy_tree(cohort, tmp_path / "c"), copy_tree(out0, tmp_path / "out")
    toml = _session_toml(cohort)
    _edit(toml, **changes)
    _refused_everywhere(cohort, out, phrase, toml)


def test_worst_3_reference_typo_keeps_existing_tables(scored, tmp_path):
    """Worst #3: a --reference typo rewrote every table with header-only tables, exit 0."""
    cohort, out0 = scored
    out = copy_tree(out0, tmp_path / "out")
    before = hashes(out)
    code, err = cli(*evaluate_args(cohort, out, "--reference", "sapien"))
    assert code == 2
    (line,) = error_lines(err)
    assert (
        line.startswith("mvbench: error: --reference 'sapien' is a keypoint source of no recording")
        and "sam3d-sim, sapiens" in line
    )
    assert hashes(out) == before


def test_model_source_name_that_escapes(scored, tmp_path):
    cohort, _ = scored
    code, err = cli("evaluate", cohort, "--model", "keypoints:../sam3d-sim", "--out", tmp_path / "o")
    assert code == 2 and "keypoint source name '../sam3d-sim' must be a plain name" in err
    assert not (tmp_path / "o").exists()
