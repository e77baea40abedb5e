"""Malformed keypoint files: each is a real file on disk, rejected by the one validation layer with a
line naming the file and the field, identically by `mvbench validate` and `mvbench evaluate`
(which scores around it, lists it in problems.csv and exits 2 unless --allow-unusable)."""

from __future__ import annotations

import pandas as pd
import pytest

from faults_util import cli, copy_tree, evaluate_args, hashes, one_camera_file, write_tiny_cohort
from helpers import KEYPOINT_FAULTS, npz_arrays, rewrite_npz
from mvbench.errors import InputError
from mvbench.keypoints import read_keypoints


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return write_tiny_cohort(tmp_path_factory.mktemp("kp") / "cohort")


def _shifted(path):
    fi = npz_arrays(path)["frame_index"]
    return dict(frame_index=fi + 100_000)


@pytest.mark.parametrize("case", sorted(KEYPOINT_FAULTS))
def test_validate_names_the_file_and_field(base, tmp_path, case):
    cohort = copy_tree(base, tmp_path / "c")
    bad = one_camera_file(cohort)
    change, phrase = KEYPOINT_FAULTS[case]
    rewrite_npz(bad, **change(bad))
    before = hashes(cohort)
    code, err = cli("validate", cohort)
    assert code == 2
    lines = [ln for ln in err.splitlines() if str(bad) in ln]
    assert len(lines) == 1 and phrase in lines[0], err
    assert err.splitlines()[-1].startswith("mvbench: error: ") and "problem(s) found" in err.splitlines()[-1]
    assert hashes(cohort) == before  # validate never writes
    with pytest.raises(InputError, match=None) as exc:  # the reader itself: same layer, same words
        read_keypoints(bad)
    assert exc.value.path == str(bad) and phrase in exc.value.problem


def test_truncated_file_is_one_line(base, tmp_path):
    cohort = copy_tree(base, tmp_path / "c")
    bad = one_camera_file(cohort)
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    code, err = cli("validate", cohort)
    assert code == 2 and f"{bad}: unreadable keypoint file" in err and "Traceback" not in err


@pytest.mark.parametrize("case", ["int16", "truncated"])
def test_worst_10_corrupt_file_evaluate_exits_2_with_count(base, tmp_path, case):
    """Worst #10 / #7: evaluate used to warn, drop the camera and exit 0. Now it still writes the
    complete tables without the file (to OUT/partial/), lists it, and exits 2 with the count unless
    --allow-unusable (which writes them to OUT)."""
    cohort = copy_tree(base, tmp_path / "c")
    bad = one_camera_file(cohort, source="sam3d-sim")
    if case == "truncated":
        bad.write_bytes(bad.read_bytes()[:200])
    else:
        rewrite_npz(bad, **KEYPOINT_FAULTS["int16"][0](bad))  # confidences 0.3–0.99 all become 0
    out = tmp_path / "out"
    code, err = cli(*evaluate_args(cohort, out))
    assert code == 2
    last = err.splitlines()[-1]
    tables = out / "partial"
    assert (
        last.startswith(f"mvbench: error: {tables / 'problems.csv'}: 1 input(s) unusable")
        and "--allow-unusable" in last
    )
    assert not (out / "per_infant.csv").exists()  # OUT's own tables: only an accepted run writes them
    problems = pd.read_csv(tables / "problems.csv")
    row = problems[problems["problem"].str.contains(str(bad), regex=False)]
    assert len(row) == 1 and row["model"].iloc[0] == "sam3d-sim" and row["camera"].iloc[0] == "cam02"
    # the other cameras were scored: the tables are complete and the camera shows as missing
    cov = pd.read_csv(tables / "coverage.csv")
    first = cov[(cov["model"] == "sam3d-sim")].iloc[0]
    assert first["cameras_with_output"] == first["cameras"] - 1
    code, err = cli(*evaluate_args(cohort, tmp_path / "out2", "--allow-unusable"))
    assert code == 0, err


def test_camera_with_disjoint_frames_is_dropped_not_scored(base, tmp_path):
    """Worst #7: a camera whose frame_index shares no frame with the others silently lowered GC
    (its frames joined the sampling grid as single-camera frames, each a miss). Now it is dropped
    and the result equals that of the same cohort without the camera's file."""
    cohort = copy_tree(base, tmp_path / "c")
    bad = one_camera_file(cohort, source="sapiens")  # the reference: its frames make the sampling grid
    without = copy_tree(base, tmp_path / "without")
    one_camera_file(without, source="sapiens").unlink()
    out_without = tmp_path / "out_without"
    assert cli(*evaluate_args(without, out_without))[0] == 0
    rewrite_npz(bad, **_shifted(bad))
    code, err = cli("validate", cohort)
    assert code == 2 and f"{bad}: 'frame_index' shares no frame with any other camera" in err
    out = tmp_path / "out"
    code, err = cli(*evaluate_args(cohort, out))
    assert code == 2 and "1 input(s) unusable" in err
    problems = pd.read_csv(out / "partial" / "problems.csv")
    row = problems[problems["problem"].str.contains("shares no frame", regex=False)]
    assert len(row) == 1 and row["camera"].iloc[0] == "cam02"
    new = pd.read_csv(out / "partial" / "per_infant.csv")
    ref = pd.read_csv(out_without / "per_infant.csv")
    pd.testing.assert_frame_equal(new, ref)
