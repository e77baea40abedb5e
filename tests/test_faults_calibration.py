"""Impossible calibration files: each a real TOML on disk, refused at load time with one line naming
the file and the field, so `mvbench validate` and `mvbench evaluate` agree and no metric is ever
computed through a NaN focal length or a rig a thousand times too large."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomli_w

from faults_util import cli, copy_tree, error_lines, evaluate_args, hashes, write_tiny_cohort
from mvbench.io import load_toml
from mvbench import read_rig
from mvbench.errors import InputError


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return write_tiny_cohort(tmp_path_factory.mktemp("calib") / "cohort")


def _edit(path, change):
    doc = load_toml(path)
    change(doc)
    path.write_text(tomli_w.dumps(doc))


def _cam(doc, i=1):
    return doc[f"cam_{i}"]


def _scale_t(doc, f):
    for k, v in doc.items():
        if k.startswith("cam_"):
            v["translation"] = [x * f for x in v["translation"]]


def _matrix_rotation(doc):
    from mvbench.rotations import rotvec_to_matrix

    R = rotvec_to_matrix(np.asarray(_cam(doc)["rotation"]))
    R[1] *= 2.0  # a scaled row: not orthonormal
    _cam(doc)["rotation"] = R.tolist()


CASES = {
    # name: (edit, phrase in the one line)
    "nan_focal": (
        lambda d: _cam(d)["matrix"][0].__setitem__(0, math.nan),
        "[cam_1] matrix holds NaN or infinite values",
    ),
    "zero_focal": (
        lambda d: _cam(d)["matrix"][1].__setitem__(1, 0.0),
        "[cam_1] matrix focal lengths must be > 0 px",
    ),
    "not_a_rotation": (_matrix_rotation, "[cam_1] rotation is not a rotation matrix"),
    "size_string": (
        lambda d: _cam(d).__setitem__("size", "1920x1080"),
        "[cam_1] size must be [width, height] in px",
    ),
    "size_negative": (
        lambda d: _cam(d).__setitem__("size", [640, -480]),
        "[cam_1] size must be two positive whole numbers",
    ),
    "units_m_on_mm": (
        lambda d: d["metadata"].__setitem__("units", "m"),
        'the translations look like millimetres: set units = "mm"',
    ),
    "units_mm_on_m": (lambda d: _scale_t(d, 1e-3), 'the translations look like metres: set units = "m"'),
    "units_missing_ambiguous": (
        lambda d: (d["metadata"].pop("units"), _scale_t(d, 0.03)),
        "[metadata] has no 'units' and the translations fit both mm and m",
    ),
    "units_unknown": (lambda d: d["metadata"].__setitem__("units", "furlong"), "unknown units 'furlong'"),
    "camera_name_escapes": (
        lambda d: _cam(d).__setitem__("name", "../sam3d-sim/cam02"),
        "camera name '../sam3d-sim/cam02' must be a plain name",
    ),
    "distortion_terms": (
        lambda d: _cam(d).__setitem__("distortions", [0.1, 0.0, 0.0]),
        "[cam_1] distortions must have 4, 5 or 8 terms",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_worst_4_impossible_calibration_is_refused(base, tmp_path, case):
    """Worst #4: all of these were accepted (NaN focal even improved the reprojection error)."""
    cohort = copy_tree(base, tmp_path / "c")
    calib = sorted(cohort.glob("*/*/calibration.toml"))[0]
    edit, phrase = CASES[case]
    _edit(calib, edit)
    with pytest.raises(InputError) as exc:
        read_rig(calib)
    assert exc.value.path == str(calib) and phrase in exc.value.problem, exc.value.problem
    before = hashes(cohort)
    code, err = cli("validate", cohort)
    assert code == 2 and f"{calib}: " in err and phrase in err and "Traceback" not in err
    assert hashes(cohort) == before


@pytest.mark.parametrize("scale, units", [(1.0, "mm"), (1e-3, "m")])
def test_missing_units_read_from_the_rigs_scale(base, tmp_path, capsys, scale, units):
    """aniposelib writes no units line: a rig in mm or in m is read right, and the choice is said."""
    cohort = copy_tree(base, tmp_path / "c")
    calib = sorted(cohort.glob("*/*/calibration.toml"))[0]
    truth = read_rig(calib)
    _edit(calib, lambda d: (d["metadata"].pop("units"), _scale_t(d, scale)))
    rig = read_rig(calib)
    assert rig.metadata["units"] == "mm"
    np.testing.assert_allclose(
        np.stack([c.t for c in rig.cameras]), np.stack([c.t for c in truth.cameras]), rtol=1e-9, atol=1e-9
    )
    assert f"translations read as {units}" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["nan_focal", "units_m_on_mm"])
def test_no_session_scorable_keeps_existing_tables(base, tmp_path, case):
    cohort = copy_tree(base, tmp_path / "c")
    out = tmp_path / "out"
    assert cli(*evaluate_args(cohort, out))[0] == 0
    # the input-hash store (cache/digests) is left out: a hash taken < 3 s after the copy is not
    # trusted (mvbench._digest.RACY_NS), so whether the failed run stores it depends on how long
    # after the copy it hashes (it failed under two pytest workers); every result file is compared
    store = ("cache/digests/",)
    before = hashes(out, ignore=store)
    assert "per_infant.csv" in before and any(k.startswith("cache/results/") for k in before)
    for calib in cohort.glob("*/*/calibration.toml"):
        _edit(calib, CASES[case][0])
    code, err = cli(*evaluate_args(cohort, out))
    assert code == 2
    (line,) = error_lines(err)
    assert (
        line.startswith(f"mvbench: error: {cohort}: nothing scored in 2 recording(s)")
        and "calibration.toml" in line
    )
    assert hashes(out, ignore=store) == before  # the earlier result is untouched


def test_one_bad_calibration_skips_its_session_and_counts(base, tmp_path):
    cohort = copy_tree(base, tmp_path / "c")
    calib = sorted(cohort.glob("*/*/calibration.toml"))[0]
    _edit(calib, CASES["nan_focal"][0])
    out = tmp_path / "out"
    code, err = cli(*evaluate_args(cohort, out))
    assert code == 2 and "1 input(s) unusable" in err
    import pandas as pd

    per = pd.read_csv(out / "partial" / "per_infant.csv").query("metric == 'reproj_px'")
    assert sorted(per.loc[per["n"] > 0, "subject"].unique()) == ["infant02"]


def test_pose2sim_in_mm_is_refused(tmp_path):
    """Pose2Sim files carry no units (metres by definition); one holding mm is caught by the content
    check instead of scoring a rig kilometres wide."""
    from mvbench.synth.rig import ring_rig

    rig = ring_rig(3)
    lines = []
    for cam in rig:
        K = cam.K.tolist()
        lines.append(
            f'[{cam.name}]\nname = "{cam.name}"\nsize = [640.0, 480.0]\n'
            f"matrix = [[{K[0][0]}, 0.0, {K[0][2]}], [0.0, {K[1][1]}, {K[1][2]}], [0.0, 0.0, 1.0]]\n"
            f"distortions = [0.0, 0.0, 0.0, 0.0]\nrotation = {cam.rvec.tolist()}\n"
            f"translation = {cam.t.tolist()}\nfisheye = false\n"
        )
    p = tmp_path / "p2s.toml"
    p.write_text("\n".join(lines) + "[metadata]\nadjusted = false\nerror = 0.0\n")
    with pytest.raises(InputError, match="look like millimetres"):
        read_rig(p)


def _pose2sim_calibration():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("Pose2Sim")  # located, not imported (its dependencies are heavy)
    if not spec or not spec.submodule_search_locations:
        pytest.skip("needs Pose2Sim's demo calibration: pip install --no-deps pose2sim==0.4.15")
    path = Path(spec.submodule_search_locations[0]) / "Demo" / "calibration" / "Calib_qualisys.toml"
    if not path.is_file():
        pytest.skip("needs Pose2Sim's demo calibration: pip install --no-deps pose2sim==0.4.15")
    return path


def test_real_pose2sim_calibration_passes_and_its_broken_copies_do_not(tmp_path):
    """Real data (pose2sim 0.4.15's Demo/calibration/Calib_qualisys.toml, a 4-camera Qualisys rig in
    metres): the checks accept it as it is, and refuse it with its translations in mm or a NaN focal."""
    real = _pose2sim_calibration()
    rig = read_rig(real)
    assert len(rig) == 4
    spread = max(np.linalg.norm(a.center - b.center) for a in rig for b in rig)
    assert 1000 < spread < 20000  # mm: a room-sized rig
    doc = load_toml(real)
    cams = [k for k, v in doc.items() if isinstance(v, dict) and "matrix" in v]
    mm = tmp_path / "mm.toml"
    mm.write_text(
        tomli_w.dumps(
            {
                k: (dict(v, translation=[x * 1000 for x in v["translation"]]) if k in cams else v)
                for k, v in doc.items()
            }
        )
    )
    with pytest.raises(InputError, match="look like millimetres"):
        read_rig(mm)
    nan = tmp_path / "nan.toml"
    first = cams[0]
    doc[first]["matrix"][0][0] = math.nan
    nan.write_text(tomli_w.dumps(doc))
    with pytest.raises(InputError, match=rf"\[{first}\] matrix holds NaN"):
        read_rig(nan)
