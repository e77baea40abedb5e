"""`mvbench import`'s inputs (issue 32, "Inputs of the new surfaces"): OpenPose JSON values that are not
numbers, numbered camera folders that contradict the calibration, anipose `config.toml` values, an
empty `pose-2d/`, a corrupt DeepLabCut `.h5` (its HDF5 error stack reduced to one line).

Every case exits 2 with one line naming the file, creates no cohort and changes no input (hashed).
"""

from __future__ import annotations

import json

import pytest

from faults_util import anipose_project, cli, error_lines, hashes, openpose_folders, write_tiny_cohort
from optional import needs


@pytest.fixture(scope="module")
def rig_file(tmp_path_factory):
    cohort = write_tiny_cohort(tmp_path_factory.mktemp("imports") / "cohort")
    return sorted(cohort.glob("*/*/calibration.toml"))[0]


def _refused(args, project, out, want):
    before = hashes(project)
    code, err = cli(*args)
    assert code == 2, err
    (line,) = error_lines(err)
    assert line.startswith(f"mvbench: error: {want}"), line
    assert "internal error" not in err
    assert hashes(project) == before and not out.exists()
    return line


@pytest.mark.parametrize(
    "value, shown", [("12.5", '"12.5"'), (None, "null"), (True, "true"), ([1, 2], "[1, 2]")]
)
def test_openpose_value_that_is_not_a_number(rig_file, tmp_path, value, shown):
    """Silent wrong / misleading: a string in a number field was parsed ("12.5" → 12.5) or was an
    internal error; null became NaN."""
    project = openpose_folders(tmp_path / "op", ["cam01", "cam02", "cam03"])
    bad = sorted((project / "cam02_json").glob("*.json"))[1]
    doc = json.loads(bad.read_text())
    doc["people"][0]["pose_keypoints_2d"][7] = value
    bad.write_text(json.dumps(doc))
    out = tmp_path / "cohort"
    _refused(
        ["import", "openpose", "--cameras-from", project, "--calibration", rig_file, "--out", out],
        project,
        out,
        f"{bad}: 'pose_keypoints_2d' holds {shown} at position 7: every value must be a number (x, y, confidence)",
    )


def test_numbered_folders_that_contradict_the_calibration(rig_file, tmp_path):
    """Silent wrong: cam04_json was mapped to calibration camera cam03 "by order"."""
    project = openpose_folders(tmp_path / "op", ["cam02", "cam04", "cam05"])
    out = tmp_path / "cohort"
    _refused(
        ["import", "openpose", "--cameras-from", project, "--calibration", rig_file, "--out", out],
        project,
        out,
        f"{project}: the camera numbers contradict the calibration: cam04_json, cam05_json have no camera of "
        f"that number among ['cam01', 'cam02', 'cam03']",
    )
    # numbers that agree, and names without numbers (matched by order), still import
    from mvbench.interop import match_cameras

    assert match_cameras(["cam3_json", "cam1_json", "cam2_json"], ["cam01", "cam02", "cam03"])[1] == "number"
    assert match_cameras(["left", "mid", "right"], ["cam01", "cam02", "cam03"])[1] == "order"


CONFIGS = {
    "nesting_word": (
        'nesting = "one"\n',
        "nesting must be a whole number of session folder levels (0 … 8; 0: the "
        "project is the session), got 'one'",
    ),
    "nesting_negative": (
        "nesting = -1\n",
        "nesting must be a whole number of session folder levels (0 … 8; 0: the "
        "project is the session), got -1",
    ),
    "nesting_fraction": ("nesting = 1.5\n", "nesting must be a whole number"),
    "nesting_bool": ("nesting = true\n", "nesting must be a whole number"),
    "regex_number": (
        "nesting = 1\n[triangulation]\ncam_regex = 5\n",
        "cam_regex must be a string such as '-cam([A-Z])$', got 5",
    ),
    "regex_no_group": (
        'nesting = 1\n[triangulation]\ncam_regex = "-cam[A-Z]$"\n',
        "cam_regex '-cam[A-Z]$' has no group",
    ),
    "regex_invalid": (
        'nesting = 1\n[triangulation]\ncam_regex = "-cam([A-Z]$"\n',
        "cam_regex '-cam([A-Z]$' is not a regular expression",
    ),
    "triangulation_not_a_table": ("nesting = 1\ntriangulation = 3\n", "'triangulation' must be a table"),
}


@pytest.mark.parametrize("case", sorted(CONFIGS))
def test_anipose_config_values(rig_file, tmp_path, case):
    """Misleading: anipose's nesting = "one" was an internal error."""
    from mvbench import read_rig

    config, want = CONFIGS[case]
    project = anipose_project(tmp_path / "ani", read_rig(rig_file), config=config)
    out = tmp_path / "cohort"
    _refused(["import", "anipose", project, "--out", out], project, out, f"{project / 'config.toml'}: {want}")


def test_anipose_empty_pose_2d(rig_file, tmp_path):
    """Misleading: an empty pose-2d/ was an internal error (IndexError)."""
    from mvbench import read_rig

    project = anipose_project(tmp_path / "ani", read_rig(rig_file))
    for p in (project / "session1" / "pose-2d").iterdir():
        p.unlink()
    out = tmp_path / "cohort"
    _refused(
        ["import", "anipose", project, "--out", out],
        project,
        out,
        f"{project / 'session1' / 'pose-2d'}: holds no DeepLabCut output (.h5 or .csv file)",
    )


@needs("tables")
def test_corrupt_dlc_h5_is_one_short_line(rig_file, tmp_path):
    """An HDF5 C error stack of 25 lines was printed inside the one-line error."""
    from mvbench import read_rig

    project = anipose_project(tmp_path / "ani", read_rig(rig_file))
    for p in sorted((project / "session1" / "pose-2d").iterdir()):
        h5 = p.with_suffix(".h5")
        h5.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 8)  # the signature, then garbage
        p.unlink()
    out = tmp_path / "cohort"
    line = _refused(
        ["import", "anipose", project, "--out", out],
        project,
        out,
        f"{project / 'session1' / 'pose-2d' / 'trial1-camA.h5'}: unreadable DeepLabCut file (HDF5ExtError: ",
    )
    assert "H5F.c" not in line and "back trace" not in line and len(line) < 400, line
    assert "Unable to open/create file" in line and line.endswith(
        "))"
    )  # the last line, its innermost cause in brackets


def test_brief_keeps_one_line():
    from mvbench.errors import brief

    stack = (
        'HDF5 error back trace\n\n  File "H5F.c", line 1, in H5Fopen\n    unable to open file\n'
        '  File "H5Fsuper.c", line 2, in H5F__super_read\n    file signature not found\n\n'
        "End of HDF5 error back trace\n\nUnable to open/create file 'x.h5'"
    )
    assert brief(OSError(stack)) == "OSError: Unable to open/create file 'x.h5' (file signature not found)"
    assert brief(ValueError("one\ntwo\nthree")) == "ValueError: three"
    assert brief(KeyError("k")) == "KeyError: 'k'"
