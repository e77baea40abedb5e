"""Several people per camera through ``mvbench import``: OpenPose / Pose2Sim JSON and DeepLabCut
(single- and multi-animal, .csv and .h5 as DeepLabCut writes them) keep every person, in the source's
order per frame, NaN-padded, with the source's person ids; a camera with one person at most per frame
keeps the single-person form. Every array is checked against the files the tests wrote."""

import json
from pathlib import Path

import numpy as np
import pytest

from mvbench import write_rig
from mvbench.camera import Camera, Rig
from mvbench.cli import main
from mvbench.errors import InputError
from mvbench.keypoints import read_keypoints
from optional import needs

J = 17  # coco17
RNG = np.random.default_rng(29)


def _rig(names=("cam01", "cam02")) -> Rig:
    """Two cameras 3 m from the origin, looking at it (enough for a calibration file)."""
    cams = []
    for i, name in enumerate(names):
        a = np.deg2rad(60.0 * i)
        centre = np.array([3000.0 * np.sin(a), -3000.0 * np.cos(a), 1500.0])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        K = [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]]
        cams.append(Camera(name, (1280, 720), K, np.zeros(5), R, -R @ centre))
    return Rig(cams)


def _person(conf=0.8, missing=()) -> np.ndarray:
    """``[J, 3]`` x, y, confidence with exact float32 values; ``missing`` joints written (0, 0, 0)."""
    p = np.column_stack([RNG.uniform(1, 1200, (J, 2)).round(2), np.full(J, conf)]).astype(np.float32)
    p[list(missing)] = 0.0
    return p


def _entry(p: np.ndarray, person_id=None) -> dict:
    e = {
        "pose_keypoints_2d": p.astype(np.float64).reshape(-1).tolist(),
        "face_keypoints_2d": [],
        "hand_left_keypoints_2d": [],
        "hand_right_keypoints_2d": [],
    }
    if person_id is not None:
        e["person_id"] = person_id
    return e


def _write(folder: Path, frames: dict[int, list[dict]], prefix="run") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f, people in frames.items():
        doc = {"version": 1.3, "people": people}
        (folder / f"{prefix}_{f:012d}_keypoints.json").write_text(json.dumps(doc))
    return folder


def _as_read(p: np.ndarray) -> np.ndarray:
    """What the reader makes of one person: (0, 0, 0) → NaN x/y, confidence 0."""
    out = p.copy()
    out[out[:, 2] <= 0, :2] = np.nan
    return out


def _expected(slots: list[list[np.ndarray]], P: int) -> np.ndarray:
    out = np.full((len(slots), P, J, 3), np.nan, dtype=np.float32)
    out[..., 2] = 0.0
    for t, people in enumerate(slots):
        for s, p in enumerate(people):
            out[t, s] = _as_read(p)
    return out


# A caregiver (A, tracked as id 4) and an infant (B, id 1) in varying order; C a third person, untracked
A = [_person(0.95, missing=(3,)) for _ in range(7)]
B = [_person(0.6, missing=(10, 11)) for _ in range(7)]
C = _person(0.4)
NOTHING = np.zeros((J, 3), np.float32)  # an entry whose keypoints are all (0, 0, 0): nobody
MULTI = {
    0: [_entry(A[0], [4]), _entry(B[0], [1])],
    1: [_entry(B[1], [1]), _entry(A[1], [4])],  # order swapped
    2: [_entry(B[2], [1])],  # one person
    3: [],  # nobody
    # three people, one untracked; an id as a bare number; `{}` and an all-zero entry: nobody
    4: [{}, _entry(NOTHING, [7]), _entry(A[4], [4]), _entry(C, [-1]), _entry(B[4], 1)],
    6: [_entry(A[6]), _entry(B[6], [-1])],
}  # frame 5 absent; no ids
MULTI_SLOTS = [[A[0], B[0]], [B[1], A[1]], [B[2]], [], [A[4], C, B[4]], [A[6], B[6]]]
MULTI_IDS = [[4, 1, -1], [1, 4, -1], [1, -1, -1], [-1, -1, -1], [4, -1, 1], [-1, -1, -1]]
SINGLE = {0: [_entry(A[0], [-1])], 1: [{}, _entry(A[1], [-1])], 2: [], 4: [_entry(NOTHING), _entry(A[4])]}


def test_openpose_folder_keeps_every_person(tmp_path):
    from mvbench.interop import read_openpose_folder

    kp, stats = read_openpose_folder(_write(tmp_path / "cam", MULTI), "coco17")
    assert kp.multi and kp.keypoints.shape == (6, 3, J, 3) and kp.keypoints.dtype == np.float32
    np.testing.assert_array_equal(kp.frame_index, [0, 1, 2, 3, 4, 6])
    np.testing.assert_array_equal(kp.keypoints, _expected(MULTI_SLOTS, 3))  # exact, NaN padding included
    np.testing.assert_array_equal(kp.person_id, MULTI_IDS)
    assert (stats.frames, stats.empty_frames, stats.multi_person_frames, stats.max_people) == (6, 1, 4, 3)
    assert stats.summary() == "6 frames, 1 with nobody, 4 with several people (at most 3 in a frame)"


def test_openpose_one_person_per_frame_stays_single(tmp_path):
    from mvbench.interop import read_openpose_folder

    kp, stats = read_openpose_folder(_write(tmp_path / "cam", SINGLE), "coco17")
    assert not kp.multi and kp.person_id is None
    want = _expected([[A[0]], [A[1]], [], [A[4]]], 1)[:, 0]
    np.testing.assert_array_equal(kp.keypoints, want)
    assert stats.summary() == "4 frames, 1 with nobody, one person at most per frame"
    # ids ≥ 0 are kept only in the several-people form; without any id there is no person_id
    kp, _ = read_openpose_folder(_write(tmp_path / "noid", {0: [_entry(A[0]), _entry(B[0])]}), "coco17")
    assert kp.multi and kp.person_id is None


def test_import_openpose_cli_writes_both_forms(tmp_path, capsys):
    rig = _rig()
    write_rig(rig, tmp_path / "calibration.toml")
    _write(tmp_path / "trial" / "cam1_json", MULTI)
    _write(tmp_path / "trial" / "cam2_json", SINGLE)
    out = tmp_path / "cohort"
    assert (
        main(
            [
                "import",
                "openpose",
                "--cameras-from",
                str(tmp_path / "trial"),
                "--calibration",
                str(tmp_path / "calibration.toml"),
                "--layout",
                "coco17",
                "--out",
                str(out),
                "--subject",
                "s1",
            ]
        )
        == 0
    )
    said = capsys.readouterr().out
    assert "cam01: 6 frames, 1 with nobody, 4 with several people (at most 3 in a frame)" in said
    assert "cam02: 4 frames, 1 with nobody, one person at most per frame" in said
    folder = out / "s1" / "session" / "trial" / "keypoints" / "openpose"
    multi, single = read_keypoints(folder / "cam01.npz"), read_keypoints(folder / "cam02.npz")
    np.testing.assert_array_equal(multi.keypoints, _expected(MULTI_SLOTS, 3))
    np.testing.assert_array_equal(multi.person_id, MULTI_IDS)
    assert single.keypoints.shape == (4, J, 3) and single.person_id is None
    assert main(["validate", str(out)]) == 0


def test_pose2sim_pose_folder_keeps_every_person(tmp_path, capsys):
    rig = Rig([c.replace(name=f"cam_{i + 1:02d}") for i, c in enumerate(_rig().cameras)])
    (tmp_path / "calibration").mkdir()
    write_rig(rig, tmp_path / "calibration" / "Calib.toml", format="pose2sim")
    (tmp_path / "Config.toml").write_text("[project]\nframe_rate = 25\n[pose]\npose_model = 'COCO_17'\n")
    _write(tmp_path / "pose" / "cam01_json", MULTI)
    _write(tmp_path / "pose" / "cam02_json", SINGLE)
    out = tmp_path / "cohort"
    assert main(["import", "pose2sim", str(tmp_path), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "cam_01: 6 frames, 1 with nobody, 4 with several people (at most 3 in a frame)" in said
    folder = out / tmp_path.name / "session" / tmp_path.name / "keypoints" / "openpose"
    kp = read_keypoints(folder / "cam_01.npz")
    np.testing.assert_array_equal(kp.keypoints, _expected(MULTI_SLOTS, 3))
    np.testing.assert_array_equal(kp.person_id, MULTI_IDS)
    assert not read_keypoints(folder / "cam_02.npz").multi


def test_openpose_bad_people_name_the_file_and_frame(tmp_path, capsys):
    from mvbench.interop import read_openpose_folder

    crowd = _write(tmp_path / "crowd", {0: [_entry(A[0])], 9: [_entry(_person()) for _ in range(33)]})
    with pytest.raises(
        InputError,
        match=r"run_000000000009_keypoints\.json: frame 9 holds 33 people, "
        r"more than the 32",
    ):
        read_openpose_folder(crowd, "coco17")
    # 32 is still fine
    many = _write(tmp_path / "many", {0: [_entry(_person()) for _ in range(32)]})
    kp, _ = read_openpose_folder(many, "coco17")
    assert kp.keypoints.shape == (1, 32, J, 3)

    mixed = _write(tmp_path / "mixed", {3: [_entry(A[0]), {"pose_keypoints_2d": [1.0, 2.0, 0.5] * 25}]})
    with pytest.raises(
        InputError,
        match=r"run_000000000003_keypoints\.json: people have 'pose_keypoints_2d' "
        r"arrays of different lengths \(51 and 75 values\)",
    ):
        read_openpose_folder(mixed, "coco17")

    twice = _write(tmp_path / "twice", {0: [_entry(A[0], [2])], 5: [_entry(A[5], [2]), _entry(B[5], [2])]})
    with pytest.raises(
        InputError,
        match=r"run_000000000005_keypoints\.json: frame 5: person_id 2 is given "
        r"to two people",
    ):
        read_openpose_folder(twice, "coco17")

    write_rig(_rig(), tmp_path / "calibration.toml")
    capsys.readouterr()
    calib, out = tmp_path / "calibration.toml", tmp_path / "cohort"
    assert (
        main(
            [
                "import",
                "openpose",
                "--camera",
                f"cam01={crowd}",
                "--calibration",
                str(calib),
                "--layout",
                "coco17",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "frame 9 holds 33 people" in err and "crowd" in err
    assert not out.exists()  # nothing half-written


# ---- DeepLabCut: multi-animal (individuals header level) as .csv and .h5 ---------------------------

BODYPARTS = ["nose", "left_shoulder", "right_shoulder", "left_hip", "right_hip"]
INDIVIDUALS = ["infant", "caregiver", "sibling"]
SCORER = "DLC_dlcrnetms5_infantsJan1shuffle1_200000"
T_DLC = 6
# which individuals DLC found in each frame (NaN for the others, as its tracker writes them)
FOUND = [
    ("infant", "caregiver"),
    ("caregiver",),
    (),
    ("infant", "sibling"),
    ("infant", "caregiver", "sibling"),
    ("sibling",),
]


def _dlc_values(found=FOUND):
    """``[T, I, B, 3]`` x, y, likelihood: NaN where an individual was not found; one bodypart of
    the sibling at likelihood 0 in frame 5 (DLC keeps a position, the likelihood says it is gone)."""
    v = np.concatenate(
        [
            RNG.uniform(1, 600, (T_DLC, len(INDIVIDUALS), len(BODYPARTS), 2)).round(3),
            RNG.uniform(0.5, 1.0, (T_DLC, len(INDIVIDUALS), len(BODYPARTS), 1)).round(4),
        ],
        -1,
    )
    for t in range(T_DLC):
        for i, name in enumerate(INDIVIDUALS):
            if name not in found[t]:
                v[t, i] = np.nan
    v[5, 2, 1, 2] = 0.0
    return v


def _dlc_frame(values, individuals=INDIVIDUALS, unique=None):
    """The DataFrame DeepLabCut writes for a multi-animal video: columns scorer / individuals /
    bodyparts / coords, integer frame rows; unique bodyparts under the individual ``single``."""
    import pandas as pd

    names, xyl = ["scorer", "individuals", "bodyparts", "coords"], ["x", "y", "likelihood"]
    cols = pd.MultiIndex.from_product([[SCORER], individuals, BODYPARTS, xyl], names=names)
    df = pd.DataFrame(values.reshape(len(values), -1), columns=cols, index=range(len(values)))
    if unique is not None:
        ucols = pd.MultiIndex.from_product([[SCORER], ["single"], unique, xyl], names=names)
        uvals = np.ones((len(values), 3 * len(unique)))
        df = df.join(pd.DataFrame(uvals, columns=ucols, index=df.index), how="outer")
    return df


def _dlc_expected(values, found=FOUND):
    """``([T, P, B, 3], person_id [T, P])`` from the values, slots in header order per frame."""
    P = max(len(f) for f in found)
    want = np.full((len(values), P, len(BODYPARTS), 3), np.nan, np.float32)
    want[..., 2] = 0.0
    pid = np.full((len(values), P), -1)
    for t, names in enumerate(found):
        for s, name in enumerate(n for n in INDIVIDUALS if n in names):
            i = INDIVIDUALS.index(name)
            want[t, s] = values[t, i]
            pid[t, s] = i
    gone = want[..., 2] <= 0
    want[gone, :2], want[gone, 2] = np.nan, 0.0
    return want, pid


def _dlc_layout():
    from mvbench.interop.anipose import layout_from_bodyparts

    return layout_from_bodyparts("dlc_people_test", BODYPARTS)


@pytest.mark.parametrize("name", ["v.csv", pytest.param("v.h5", marks=needs("tables"))])
def test_dlc_multi_animal_csv_and_h5_keep_every_individual(tmp_path, name):
    from mvbench.interop.anipose import read_dlc, read_dlc_table

    values = _dlc_values()
    df = _dlc_frame(values, unique=["mat_corner"])
    if name.endswith(".h5"):
        df.to_hdf(tmp_path / name, key="df_with_missing", format="table", mode="w")  # as DeepLabCut writes it
    else:
        df.to_csv(tmp_path / name)
        assert (tmp_path / name).read_text().splitlines()[1].startswith("individuals,infant,infant")
    want, pid = _dlc_expected(values)
    table = read_dlc_table(tmp_path / name)
    assert (table.scorer, table.bodyparts, table.individuals, table.left_out) == (
        SCORER,
        BODYPARTS,
        INDIVIDUALS,
        ["mat_corner"],
    )
    kp, stats = read_dlc(tmp_path / name, _dlc_layout())
    assert kp.multi and kp.keypoints.shape == (T_DLC, 3, len(BODYPARTS), 3)
    np.testing.assert_array_equal(kp.keypoints, want)
    np.testing.assert_array_equal(kp.person_id, pid)
    np.testing.assert_array_equal(kp.frame_index, np.arange(T_DLC))
    assert stats.summary() == (
        "6 frames, 1 with nobody, 3 with several people (at most 3 in a frame); "
        "unique bodyparts of 'single' left out (mat_corner)"
    )


def test_dlc_one_individual_per_frame_and_single_animal_stay_single(tmp_path):
    import pandas as pd

    from mvbench.interop.anipose import read_dlc

    found = [("infant",), ("caregiver",), (), ("sibling",), ("infant",), ("infant",)]
    values = _dlc_values(found)
    _dlc_frame(values).to_csv(tmp_path / "one.csv")
    kp, stats = read_dlc(tmp_path / "one.csv", _dlc_layout())
    assert not kp.multi and kp.person_id is None and stats.max_people == 1
    np.testing.assert_array_equal(kp.keypoints, _dlc_expected(values, found)[0][:, 0])

    # a single-animal file (three header rows): the single-person form, values as written
    cols = pd.MultiIndex.from_product(
        [[SCORER], BODYPARTS, ["x", "y", "likelihood"]], names=["scorer", "bodyparts", "coords"]
    )
    pd.DataFrame(values[:, 0].reshape(T_DLC, -1), columns=cols).to_csv(tmp_path / "single.csv")
    kp, stats = read_dlc(tmp_path / "single.csv", _dlc_layout())
    assert not kp.multi and stats.summary() == "6 frames, 3 with nobody, one person at most per frame"
    want = values[:, 0].astype(np.float32)
    want[np.isnan(want[..., 2]), 2] = 0.0
    np.testing.assert_array_equal(kp.keypoints, want)


def test_dlc_bad_multi_animal_files(tmp_path):
    import pandas as pd

    from mvbench.interop.anipose import read_dlc, read_dlc_table

    df = _dlc_frame(_dlc_values())
    df = df.drop(columns=[(SCORER, "sibling", "nose", c) for c in ("x", "y", "likelihood")])
    df.to_csv(tmp_path / "odd.csv")
    with pytest.raises(
        InputError,
        match=r"odd\.csv: individuals hold different bodyparts \(infant: nose, "
        r"left_shoulder.*; sibling: left_shoulder, .*\)",
    ):
        read_dlc_table(tmp_path / "odd.csv")

    crowd = [f"ind{i}" for i in range(33)]
    cols = pd.MultiIndex.from_product(
        [[SCORER], crowd, BODYPARTS, ["x", "y", "likelihood"]],
        names=["scorer", "individuals", "bodyparts", "coords"],
    )
    v = np.full((3, len(crowd), len(BODYPARTS), 3), 0.9)
    v[:2, 2:] = np.nan  # two individuals in frames 10 and 11, all 33 in frame 12
    pd.DataFrame(v.reshape(3, -1), columns=cols, index=[10, 11, 12]).to_csv(tmp_path / "crowd.csv")
    with pytest.raises(InputError, match=r"crowd\.csv: frame 12 holds 33 people, more than the 32"):
        read_dlc(tmp_path / "crowd.csv", _dlc_layout())


@pytest.fixture
def forget_dlc_layout(tmp_path):
    """The layout the anipose import registers, dropped afterwards so no other test sees it."""
    yield "dlc_people29"
    from mvbench import layouts

    layouts.LAYOUTS._layouts.pop("dlc_people29", None)
    layouts._COHORT_FOLDERS.pop(str((tmp_path / "cohort" / layouts.COHORT_LAYOUT_FOLDER).resolve()), None)


@needs("tables")  # one camera's 2D is DeepLabCut's .h5
def test_import_anipose_multi_animal_project(tmp_path, capsys, forget_dlc_layout):
    rig = Rig([c.replace(name=n) for c, n in zip(_rig().cameras, ("A", "B"))])
    proj = tmp_path / "infants"
    (proj / "s1" / "calibration").mkdir(parents=True)
    (proj / "s1" / "pose-2d").mkdir()
    (proj / "config.toml").write_text('project = "people29"\nnesting = 1\n')
    write_rig(rig, proj / "s1" / "calibration" / "calibration.toml")
    va, vb = _dlc_values(), _dlc_values([("infant",)] * T_DLC)
    h5 = proj / "s1" / "pose-2d" / "trial1-camA.h5"
    _dlc_frame(va).to_hdf(h5, key="df_with_missing", format="table", mode="w")
    _dlc_frame(vb).to_csv(proj / "s1" / "pose-2d" / "trial1-camB.csv")
    out = tmp_path / "cohort"
    assert main(["import", "anipose", str(proj), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "A: 6 frames, 1 with nobody, 3 with several people (at most 3 in a frame)" in said
    assert "B: 6 frames, 0 with nobody, one person at most per frame" in said
    folder = out / "infants" / "s1" / "trial1" / "keypoints" / "dlc"
    a, b = read_keypoints(folder / "A.npz"), read_keypoints(folder / "B.npz")
    want, pid = _dlc_expected(va)
    np.testing.assert_array_equal(a.keypoints, want)
    np.testing.assert_array_equal(a.person_id, pid)
    np.testing.assert_array_equal(b.keypoints, _dlc_expected(vb, [("infant",)] * T_DLC)[0][:, 0])
    assert a.layout == b.layout == forget_dlc_layout
    assert main(["validate", str(out)]) == 0


# ---- real data: the Pose2Sim 0.4.15 demo, two and three people in two of its cameras ------------------


def test_real_pose2sim_demo_keeps_every_person(tmp_path):
    """Every person of Pose2Sim's demo JSON, slot for slot as the files list them (people with no
    keypoint dropped, (0, 0, 0) → NaN, confidence 0)."""
    from helpers import pose2sim_demo

    demo = pose2sim_demo()
    out = tmp_path / "cohort"
    assert main(["import", "pose2sim", str(demo), "--out", str(out), "--subject", "demo"]) == 0
    folder = out / "demo" / "session" / "Demo" / "keypoints" / "openpose"
    shapes = {}
    for cam in ("cam1", "cam2", "cam3", "cam4"):
        files = sorted((demo / "pose" / f"{cam}_json").glob("*.json"))
        frames = []
        for f in files:
            people = [
                np.asarray(p["pose_keypoints_2d"], np.float64).reshape(-1, 3)
                for p in json.loads(f.read_text())["people"]
            ]
            people = [p.astype(np.float32) for p in people if (p[:, 2] > 0).any()]
            for p in people:
                p[p[:, 2] <= 0] = [np.nan, np.nan, 0.0]
            frames.append(people)
        P = max(len(p) for p in frames)
        want = np.full((len(files), P, 25, 3), np.nan, np.float32)
        want[..., 2] = 0.0
        for t, people in enumerate(frames):
            want[t, : len(people)] = people
        kp = read_keypoints(folder / f"cam_0{cam[-1]}.npz")
        np.testing.assert_array_equal(kp.keypoints, want if P > 1 else want[:, 0])
        shapes[cam] = kp.keypoints.shape
    assert shapes == {
        "cam1": (100, 3, 25, 3),
        "cam2": (100, 2, 25, 3),
        "cam3": (100, 25, 3),
        "cam4": (100, 25, 3),
    }
