"""`mvbench validate` and `mvbench evaluate` judge alike (issue 32, "validate and every command judge
alike"), with real malformed files.

`evaluate` reads only the sampled frames and used to drop silently a camera that `validate`
rejects or warns about (fractional frame numbers, x = 1e30, a 0-frame file), moving another model's
numbers. Now every refusal and every warning of `validate` is, per file, a row of `problems.csv`
(refusals count as unusable: exit 2, the tables go to OUT/partial/ and OUT's own stay as they were).
Recordings a `session.toml` lists and held-out subjects `cohort.toml` lists without data are
problems in both; a camera with wrong (swapped) extrinsics is warned about by evaluate with
`triangulate`'s line.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from faults_util import (
    cli,
    cli_output,
    copy_tree,
    error_lines,
    evaluate_args,
    hashes,
    one_camera_file,
    write_tiny_cohort,
)
from helpers import KEYPOINT_FAULTS, npz_arrays, rewrite_npz


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return write_tiny_cohort(tmp_path_factory.mktemp("judging") / "cohort")


def _frac_all(a):  # fractional frame numbers
    a["frame_index"] = a["frame_index"] + 0.5


def _frac_unsampled(a):  # one fractional frame number on a row evaluate never reads
    fi = a["frame_index"].astype(np.float64)
    fi[3] += 0.5
    a["frame_index"] = fi


def _huge_x_sampled(a):
    a["keypoints"][10, 5, 0] = 1e30  # frame 10: sampled


def _huge_x_unsampled(a):
    a["keypoints"][3, 5, 0] = 1e30


def _conf_unsampled(a):
    a["keypoints"][3, 5, 2] = 7.0  # a confidence of 7 where evaluate does not look


def _zero_frames(a):
    for k in ("keypoints", "frame_index", "bbox", "keypoints_3d"):
        if k in a:
            a[k] = a[k][:0]


def _zero_frames_stale_bbox(a):
    a["keypoints"], a["frame_index"] = a["keypoints"][:0], a["frame_index"][:0]


EDITS = {
    "fractional_frames": _frac_all,
    "fractional_unsampled": _frac_unsampled,
    "x_1e30_sampled": _huge_x_sampled,
    "x_1e30_unsampled": _huge_x_unsampled,
    "confidence_unsampled": _conf_unsampled,
    "zero_frames": _zero_frames,
    "zero_frames_stale_bbox": _zero_frames_stale_bbox,
}


def _validate_findings(cohort):
    """``(code, errors, warnings)``: validate's ``PATH: PROBLEM`` lines."""
    code, err = cli("validate", cohort)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    warnings = [ln[len("warning: ") :] for ln in lines if ln.startswith("warning: ")]
    errors = [ln for ln in lines if not ln.startswith(("warning: ", "mvbench: "))]
    return code, errors, warnings


@pytest.mark.parametrize("source", ["sam3d-sim", "sapiens"])
@pytest.mark.parametrize("case", sorted(EDITS))
def test_evaluate_lists_what_validate_finds_per_file(base, tmp_path, case, source):
    cohort = copy_tree(base, tmp_path / "c")
    bad = one_camera_file(cohort, source=source)
    arrays = npz_arrays(bad)
    EDITS[case](arrays)
    np.savez(bad, **arrays)
    v_code, errors, warnings = _validate_findings(cohort)
    assert errors or warnings, "validate found nothing: the case is not a fault"
    assert all(str(bad) in f for f in errors + warnings)
    out = tmp_path / "out"
    code, err = cli(*evaluate_args(cohort, out))
    tables = out / "partial" if errors else out
    problems = pd.read_csv(tables / "problems.csv")
    texts = problems["problem"].tolist()
    for finding in errors + warnings:
        rows = [t for t in texts if t.startswith(finding)]
        assert len(rows) == 1, (finding, texts)  # once, whichever model reads the file
        assert f"warning: {rows[0]}" in err  # and said on stderr
    listed = [t for t in texts if str(bad) in t]
    assert len(listed) == len(errors) + len(warnings), texts  # nothing evaluate finds that validate does not
    assert v_code == (2 if errors else 0)
    assert code == (2 if errors else 0), err
    if errors:
        assert error_lines(err)[-1].startswith(
            f"mvbench: error: {tables / 'problems.csv'}: 1 input(s) unusable"
        )
        assert not (out / "per_infant.csv").exists()  # OUT's own tables: only an accepted set


def test_a_refused_evaluate_keeps_the_complete_table_set(base, tmp_path):
    """In 54 cases an evaluate that exited 2 replaced the good tables already in --out."""
    cohort = copy_tree(base, tmp_path / "c")
    out = tmp_path / "out"
    assert cli(*evaluate_args(cohort, out))[0] == 0
    good = hashes(out, ignore=("cache/",))
    bad = one_camera_file(cohort, source="sam3d-sim")
    bad.write_bytes(bad.read_bytes()[:300])  # truncated
    code, err = cli(*evaluate_args(cohort, out))
    assert code == 2
    assert error_lines(err)[-1] == (
        f"mvbench: error: {out / 'partial' / 'problems.csv'}: 1 input(s) unusable (corrupt or invalid file, rejected "
        f"model output): the tables without them are in {out / 'partial'} and {out}'s own tables are unchanged; fix "
        f"the inputs, or pass --allow-unusable to write the tables to {out}"
    )
    assert {k: v for k, v in hashes(out, ignore=("cache/", "partial/")).items()} == good
    assert (out / "partial" / "manifest.json").is_file()
    fresh = tmp_path / "fresh"  # a first run refused: report points at partial/
    assert cli(*evaluate_args(cohort, fresh))[0] == 2
    code, err = cli("report", fresh, "--baseline", "sapiens", "--out", tmp_path / "report")
    assert code == 2 and error_lines(err) == [
        f"mvbench: error: {fresh / 'per_infant.csv'}: not found: {fresh / 'partial'} holds the tables of an evaluate "
        f"that refused some input (its problems.csv says which); fix them, or accept those tables with evaluate "
        f"--allow-unusable"
    ]
    # accepted: the tables go to OUT, and the superseded partial/ is removed
    assert cli(*evaluate_args(cohort, out, "--allow-unusable"))[0] == 0
    assert not (out / "partial").exists()
    assert hashes(out, ignore=("cache/",)) != good


def test_listed_recording_and_heldout_subject_without_data(base, tmp_path):
    """Silent wrong: a recording listed in session.toml but missing, or a held-out infant listed in
    cohort.toml with no data, disappeared from validate and evaluate alike."""
    import shutil

    cohort = copy_tree(base, tmp_path / "c")
    session = cohort / "infant01" / "s1"
    toml = session / "session.toml"
    toml.write_text(toml.read_text().replace('"rec01",', '"rec01",\n    "rec02",'))
    shutil.rmtree(cohort / "infant02")
    missing_rec = (
        f"{session / 'rec02'}: recording rec02 is listed in {toml} but missing (no folder with keypoints/ "
        f"or videos/): restore it, or take it off the list"
    )
    missing_subject = (
        f"{cohort / 'infant02'}: held-out subject infant02 is listed in {cohort / 'cohort.toml'} but "
        f"has no recording (no <subject>/<session>/session.toml with recordings)"
    )
    code, errors, _ = _validate_findings(cohort)
    assert code == 2 and errors == [missing_rec, missing_subject]
    out = tmp_path / "out"
    code, err = cli(*evaluate_args(cohort, out))
    assert code == 2 and f"warning: {missing_rec}" in err and f"warning: {missing_subject}" in err
    problems = pd.read_csv(out / "partial" / "problems.csv")
    rows = problems[problems["problem"].isin([missing_rec, missing_subject])]
    assert rows[["subject", "recording"]].fillna("").values.tolist() == [
        ["infant01", "rec02"],
        ["infant02", ""],
    ]
    assert error_lines(err)[-1].startswith(
        f"mvbench: error: {out / 'partial' / 'problems.csv'}: 2 input(s) unusable"
    )
    assert cli(*evaluate_args(cohort, out, "--allow-unusable"))[0] == 0


def test_swapped_extrinsics_are_warned_as_triangulate_warns(tmp_path):
    """Silent wrong: two cameras' extrinsics swapped gave 137–185 px in one session and no warning
    from evaluate (triangulate has one)."""
    import tomllib

    import tomli_w

    from mvbench.synth import SynthConfig, write_cohort

    cohort = tmp_path / "c"
    write_cohort(
        cohort,
        SynthConfig(
            subjects=2,
            train_subjects=0,
            sessions_per_subject=1,
            recordings_per_session=1,
            frames=100,
            cameras=5,
            image_size=(640, 480),
            seed=11,
            keypoint_form="plain",
        ),
        overwrite=True,
    )
    out = tmp_path / "out"
    code, err = cli(
        "evaluate", cohort, "--model", "keypoints:sapiens", "--out", tmp_path / "clean", "--no-progress"
    )
    assert code == 0 and "residuals biased" not in err  # the true calibration: no warning
    calib = cohort / "infant01" / "s1" / "calibration.toml"
    doc = tomllib.loads(calib.read_text())
    a, b = [k for k in doc if k.startswith("cam_")][:2]
    for key in ("rotation", "translation"):
        doc[a][key], doc[b][key] = doc[b][key], doc[a][key]
    calib.write_text(tomli_w.dumps(doc))
    code, err = cli("evaluate", cohort, "--model", "keypoints:sapiens", "--out", out, "--no-progress")
    assert code == 0  # a warning, not a refusal: the files are valid
    flagged = [ln for ln in err.splitlines() if "residuals biased" in ln]
    assert [ln.split(": camera ")[1].split(":")[0] for ln in flagged] == ["cam01", "cam02"]
    for ln in flagged:
        assert ln.startswith("warning: infant01/s1/rec01: camera cam0") and ln.endswith(
            "its calibration disagrees with the detections; consider recalibrating it"
        )
    problems = pd.read_csv(out / "problems.csv")
    assert sorted(problems.loc[problems["problem"].str.contains("residuals biased"), "camera"]) == [
        "cam01",
        "cam02",
    ]
    code, printed, err = cli_output(
        "triangulate", cohort / "infant01" / "s1", "--source", "sapiens", "--stride", "10"
    )
    assert code == 0, err
    said = [ln.strip() for ln in printed.splitlines() if "residuals biased" in ln]
    assert [ln.split(":")[0] for ln in said] == [
        "camera cam01",
        "camera cam02",
    ]  # the same cameras, the same line


def _full_read_verdict(path, size):
    """What a plain full read says, without check_keypoint_file's shortcut for clean files."""
    from mvbench.errors import InputError
    from mvbench.keypoints import read_keypoints
    from mvbench.keypoint_checks import FileCheck
    from mvbench.keypoint_checks import _warnings

    try:
        kp = read_keypoints(path)
    except InputError as exc:
        return FileCheck(str(exc))
    return FileCheck(None, _warnings(str(path), kp.keypoints, size))


def test_the_clean_file_shortcut_gives_the_full_reads_verdict(base, tmp_path):
    """check_keypoint_file skips the full read for a clean plain file (evaluate judges every file it
    scores); on every malformed file of the fault tests, and on clean ones, its verdict and words are
    those of the full read."""
    import mvbench.keypoint_checks as files
    from mvbench.keypoint_checks import check_keypoint_file

    source = one_camera_file(base)
    size = (640, 480)
    cases = {
        "clean": None,
        **{f"kp_{k}": v[0] for k, v in KEYPOINT_FAULTS.items()},
        **{f"edit_{k}": v for k, v in EDITS.items()},
    }
    for name, change in cases.items():
        path = tmp_path / f"{name}.npz"
        path.write_bytes(source.read_bytes())
        if name.startswith("kp_"):
            rewrite_npz(path, **change(path))
        elif change is not None:
            arrays = npz_arrays(path)
            change(arrays)
            np.savez(path, **arrays)
        files._check.cache_clear()
        assert check_keypoint_file(path, size) == _full_read_verdict(path, size), name
    clean = tmp_path / "clean.npz"
    assert files._screen(clean, size) is not None  # the shortcut is taken for the clean file …
    assert (
        files._screen(tmp_path / "kp_confidence_5.npz", size) is None
    )  # … and not where a full read refuses
