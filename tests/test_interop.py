"""Real projects in and out: OpenPose / Pose2Sim / anipose+DeepLabCut folders built from the
synthetic cohort's ground truth → import → validate → triangulate → export (TRC, C3D, CSV) →
``trc:`` model source, every step checked against the known truth."""

import json
from pathlib import Path

import numpy as np
import pytest

from mvbench import read_rig, write_rig
from mvbench.camera import Rig
from mvbench.cli import main
from mvbench.keypoints import read_keypoints
from mvbench.layouts import convert
from mvbench.synth import load_ground_truth
from optional import needs

from helpers import pose2sim_demo

N_FRAMES = 40
GAPS = (7, 8, 21)  # frame files that do not exist
FRAMES = np.array([f for f in range(N_FRAMES) if f not in GAPS], dtype=np.int64)
CONF = 0.9


def _truth(cohort, layout):
    """``(rig, world [T, J, 3] mm in layout, px [C, T, J, 2])`` of the first held-out recording."""
    rec = next(r for r in cohort.recordings if r.session.role == "heldout")
    gt = load_ground_truth(rec.ground_truth_path)
    rig = rec.session.rig()
    world = convert(gt["keypoints_3d"][FRAMES], "goliath308", layout)
    return rig, world, rig.project(world)


def _flat(px_tj, conf):
    """OpenPose's flat [x, y, c] * J with (0, 0, 0) where missing."""
    a = np.column_stack([px_tj, np.full(len(px_tj), conf)])
    a[~np.isfinite(a).all(-1)] = 0.0
    return a.reshape(-1).tolist()


def _write_openpose(folder: Path, px_c, *, empty=(), braces=(), prefix="vid"):
    """One camera's JSON folder, one person per frame: ``empty`` frames have no people, ``braces``
    frames a ``{}`` entry (plus the person). Several people per frame: ``test_import_people.py``."""
    folder.mkdir(parents=True)
    for t, f in enumerate(FRAMES):
        people = (
            []
            if f in empty
            else [
                {
                    "person_id": [-1],
                    "pose_keypoints_2d": _flat(px_c[t], CONF),
                    "face_keypoints_2d": [],
                    "hand_left_keypoints_2d": [],
                }
            ]
        )
        if f in braces:
            people.insert(0, {})
        (folder / f"{prefix}_{f:012d}_keypoints.json").write_text(
            json.dumps({"version": 1.3, "people": people})
        )


EMPTY, BRACES = (3, 30), (4, 11)


def _openpose_project(root: Path, px, names):
    for c, name in enumerate(names):
        _write_openpose(root / name, px[c], empty=EMPTY if c == 0 else (), braces=BRACES if c == 0 else ())


def _check_imported(kp, px_c, c):
    np.testing.assert_array_equal(kp.frame_index, FRAMES)  # gaps kept
    has = np.isfinite(px_c).all(-1)
    got = kp.keypoints
    empty = np.isin(FRAMES, EMPTY) if c == 0 else np.zeros(len(FRAMES), bool)
    assert np.isnan(got[empty, :, :2]).all() and (got[empty, :, 2] == 0).all()
    ok = has & ~empty[:, None]
    np.testing.assert_allclose(got[..., :2][ok], px_c[ok], atol=1e-3)
    np.testing.assert_allclose(got[..., 2][ok], CONF, atol=1e-6)
    assert np.isnan(got[..., :2][~has]).all() and (got[..., 2][~has] == 0).all()  # (0,0,0) → NaN, conf 0


# ---- OpenPose: import → validate → triangulate → export → trc: source --------------------------------


@pytest.fixture(scope="module")
def openpose_cohort(small_cohort, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("openpose")
    rig, world, px = _truth(small_cohort, "body25b")
    calib = tmp / "calibration.toml"
    write_rig(rig, calib)
    _openpose_project(tmp / "trial", px, [f"cam{c + 1}_json" for c in range(len(rig))])  # cam1_json ↔ cam01
    out = tmp / "cohort"
    assert (
        main(
            [
                "import",
                "openpose",
                "--cameras-from",
                str(tmp / "trial"),
                "--calibration",
                str(calib),
                "--layout",
                "body25b",
                "--out",
                str(out),
                "--subject",
                "s1",
                "--fps",
                "30",
            ]
        )
        == 0
    )
    rec_dir = out / "s1" / "session" / "trial"
    assert main(["validate", str(out)]) == 0
    assert main(["triangulate", str(rec_dir.parent), "--source", "openpose"]) == 0
    return tmp, out, rec_dir, rig, world, px


def test_openpose_import_reads_every_case(openpose_cohort, capsys):
    _, _, rec_dir, rig, _, px = openpose_cohort
    for c, cam in enumerate(rig.names):
        _check_imported(read_keypoints(rec_dir / "keypoints" / "openpose" / f"{cam}.npz"), px[c], c)


def test_triangulated_openpose_matches_truth(openpose_cohort):
    from mvbench.triangulation import read_triangulation

    _, _, rec_dir, _, world, _ = openpose_cohort
    tri, meta = read_triangulation(rec_dir / "triangulated" / "openpose.npz")
    np.testing.assert_array_equal(meta["frame_index"], FRAMES)
    has = np.isfinite(world).all(-1)
    assert np.nanmax(np.abs(tri.points[has] - world[has])) < 0.05  # mm, from float32 pixels
    assert np.isnan(tri.points[~has]).all()  # head_top: no truth, no point


def test_export_trc_csv_round_trip(openpose_cohort):
    from mvbench.interop.csv3d import read_csv3d
    from mvbench.interop.trc import read_trc, to_axes
    from mvbench.layouts import get_layout
    from mvbench.triangulation import read_triangulation

    tmp, _, rec_dir, _, world, _ = openpose_cohort
    tri, _ = read_triangulation(rec_dir / "triangulated" / "openpose.npz")
    keep = np.isfinite(tri.points).all(-1).any(0)
    lay = get_layout("body25b")
    for up in ("z", "y"):
        assert (
            main(
                [
                    "export",
                    str(rec_dir),
                    "--source",
                    "openpose",
                    "--format",
                    "trc",
                    "--up",
                    up,
                    "--out",
                    str(tmp / f"x_{up}.trc"),
                ]
            )
            == 0
        )
        d = read_trc(tmp / f"x_{up}.trc")
        assert d.units == "m" and d.rate == 30.0 and d.names == [n for n, k in zip(lay.markers, keep) if k]
        np.testing.assert_array_equal(d.frame_index, FRAMES)
        want = to_axes(tri.points[:, keep], up) / 1000.0
        assert np.nanmax(np.abs(d.points - want)) < 1e-6  # m
        np.testing.assert_array_equal(np.isnan(d.points), np.isnan(want))
    # Y-up: the world's z (up) is the file's Y; x → Z, y → X (a rotation, Pose2Sim's zup2yup)
    dz, dy = read_trc(tmp / "x_z.trc"), read_trc(tmp / "x_y.trc")
    np.testing.assert_allclose(dy.points[..., 1], dz.points[..., 2], atol=1e-9)
    np.testing.assert_allclose(dy.points[..., [2, 0]], dz.points[..., [0, 1]], atol=1e-9)
    assert np.nanmax(np.abs(dz.points - world[:, keep] / 1000.0)) < 1e-4  # against the truth, m

    assert (
        main(["export", str(rec_dir), "--source", "openpose", "--format", "csv", "--out", str(tmp / "x.csv")])
        == 0
    )
    pts, names, fi = read_csv3d(tmp / "x.csv")
    import pandas as pd

    df = pd.read_csv(tmp / "x.csv")
    np.testing.assert_array_equal(fi, FRAMES)
    assert names == [n for n, k in zip(lay.keypoints, keep) if k]
    assert np.nanmax(np.abs(pts - tri.points[:, keep])) < 1e-6
    assert df["nose_error"].max() < 0.05 and (df["nose_ncams"] >= 3).all()  # clean data: ~0 px


@needs("ezc3d")
def test_export_c3d_round_trip(openpose_cohort):
    from mvbench.interop.c3d import read_c3d
    from mvbench.triangulation import read_triangulation

    tmp, _, rec_dir, _, _, _ = openpose_cohort
    tri, _ = read_triangulation(rec_dir / "triangulated" / "openpose.npz")
    keep = np.isfinite(tri.points).all(-1).any(0)
    assert (
        main(["export", str(rec_dir), "--source", "openpose", "--format", "c3d", "--out", str(tmp / "x.c3d")])
        == 0
    )
    c = read_c3d(tmp / "x.c3d")
    assert c.units == "mm" and c.rate == 30.0
    rows = np.searchsorted(c.frame_index, FRAMES)
    np.testing.assert_array_equal(c.frame_index[rows], FRAMES)
    assert np.isnan(c.points[np.isin(c.frame_index, GAPS)]).all()  # C3D is contiguous: gaps are empty frames
    assert np.nanmax(np.abs(c.points[rows] - tri.points[:, keep])) / 1000.0 < 1e-6  # m


def test_trc_source_scores_pa_mpjpe(openpose_cohort):
    """The exported Y-up TRC read back as a model through the rig: PA-MPJPE ≈ 0 against the
    reference triangulated from the same 2D; its multi-view metrics are unscored."""
    import pandas as pd

    from mvbench.sources import resolve

    tmp, out, rec_dir, rig, world, _ = openpose_cohort
    from mvbench.cohort import load_cohort

    rec = load_cohort(out).recordings[0]
    src = resolve(f"p2s=trc:{tmp / 'x_y.trc'}:up=y")
    kp = src.predict(rec, rig.names[2], FRAMES)
    has = np.isfinite(world).all(-1)
    want = rig[2].world_to_camera(world)
    assert kp.layout == "body25b"
    assert np.nanmax(np.abs(kp.keypoints_3d[has] - want[has])) < 0.1  # mm
    np.testing.assert_allclose(kp.keypoints[..., :2][has], rig[2].project(world)[has], atol=0.05)
    assert (kp.keypoints[..., 2] == 0).all()
    ev = tmp / "eval"
    assert (
        main(
            [
                "evaluate",
                str(out),
                "--model",
                "keypoints:openpose",
                "--model",
                f"p2s=trc:{tmp / 'x_y.trc'}:up=y",
                "--reference",
                "openpose",
                "--stride",
                "1",
                "--out",
                str(ev),
                "--no-progress",
            ]
        )
        == 0
    )
    r = pd.read_csv(ev / "per_recording.csv").set_index(["model", "metric"])
    assert r.loc[("p2s", "pa_mpjpe_core11_mm"), "value"] < 0.05
    assert r.loc[("p2s", "pa_mpjpe_core11_mm"), "n"] > 0
    assert r.loc[("p2s", "reproj_px"), "n"] == 0
    assert r.loc[("p2s", "pck2_body"), "value"] == pytest.approx(1.0)


# ---- Pose2Sim: Config.toml, calibration/ in metres, cam01_json ↔ cam_01 ------------------------------


def test_pose2sim_project(small_cohort, tmp_path):
    rig0, world, _ = _truth(small_cohort, "body25b")
    # Pose2Sim's calibration: sections named after the cameras, metres, 4 distortion terms
    rig = Rig([c.replace(name=f"cam_{i + 1:02d}", dist=c.dist[:4]) for i, c in enumerate(rig0.cameras)])
    px = rig.project(world)
    proj = tmp_path / "Project"
    (proj / "calibration").mkdir(parents=True)
    write_rig(rig, proj / "calibration" / "Calib_board.toml", format="pose2sim")
    (proj / "Config.toml").write_text("[project]\nframe_rate = 60\n[pose]\npose_model = 'BODY_25'\n")
    trial = proj / "Trial_1"
    trial.mkdir()
    (trial / "Config.toml").write_text(
        "[pose]\npose_model = 'BODY_25B'\n"
    )  # the trial's overrides the project's
    _openpose_project(trial / "pose", px, [f"cam{c + 1:02d}_json" for c in range(len(rig))])
    out = tmp_path / "cohort"
    assert main(["import", "pose2sim", str(trial), "--out", str(out)]) == 0
    sess = out / "Project" / "session"
    assert "fps = 60.0" in (sess / "session.toml").read_text()
    loaded = read_rig(sess / "calibration.toml")
    np.testing.assert_allclose(loaded.t, rig.t, atol=1e-9)  # metres became mm, once
    for c, cam in enumerate(rig.names):
        kp = read_keypoints(sess / "Trial_1" / "keypoints" / "openpose" / f"{cam}.npz")
        assert kp.layout == "body25b"
        _check_imported(kp, px[c], c)
    assert main(["validate", str(out)]) == 0
    assert main(["triangulate", str(sess), "--source", "openpose", "--method", "dlt"]) == 0
    assert (
        main(
            [
                "export",
                str(sess / "Trial_1"),
                "--source",
                "openpose",
                "--format",
                "trc",
                "--up",
                "y",
                "--out",
                str(tmp_path / "t.trc"),
            ]
        )
        == 0
    )
    from mvbench.interop.trc import from_axes, read_trc

    d = read_trc(tmp_path / "t.trc")
    has = np.isfinite(world).all(-1)
    back = np.full(world.shape, np.nan)
    back[:, np.isfinite(world).all(-1).any(0)] = from_axes(d.points, "y") * 1000.0
    assert np.nanmax(np.abs(back[has] - world[has])) < 0.05  # mm


def test_pose2sim_prefers_pose_associated(small_cohort, tmp_path):
    from mvbench.interop.pose2sim import read_trial

    rig0, world, px = _truth(small_cohort, "body25b")
    rig = Rig([c.replace(name=f"cam_{i + 1:02d}", dist=c.dist[:4]) for i, c in enumerate(rig0.cameras)])
    (tmp_path / "calibration").mkdir()
    write_rig(rig, tmp_path / "calibration" / "Calib.toml", format="pose2sim")
    (tmp_path / "Config.toml").write_text(
        "[project]\nframe_rate = 25\n[pose]\npose_model = 'Body_with_feet'\n"
    )
    for sub in ("pose", "pose-associated"):
        for c in range(len(rig)):
            (tmp_path / sub / f"cam{c + 1}_json").mkdir(parents=True)
            (tmp_path / sub / f"cam{c + 1}_json" / "x_0.json").write_text('{"people": []}')
    t = read_trial(tmp_path)
    assert t.pose_dir.name == "pose-associated" and t.layout == "halpe26" and t.fps == 25.0
    assert {c: p.name for c, p in t.folders.items()} == {f"cam_{i:02d}": f"cam{i}_json" for i in range(1, 5)}
    assert t.rule == "number"


# ---- anipose + DeepLabCut: bodyparts layout in COHORT/layouts, seen by every command -------------------

BODYPARTS = [
    "nose",
    "neck",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_hip",
    "right_hip",
]


def _dlc_frame(px_c, likelihood):
    import pandas as pd

    cols = pd.MultiIndex.from_product(
        [["DLC_resnet50_infantsJan1shuffle1_1000"], BODYPARTS, ["x", "y", "likelihood"]],
        names=["scorer", "bodyparts", "coords"],
    )
    vals = np.concatenate([px_c, np.broadcast_to(likelihood, px_c.shape[:-1])[..., None]], axis=-1)
    return pd.DataFrame(vals.reshape(len(px_c), -1), columns=cols)


def _forget_layout(name):
    """Drop ``name`` from the in-process registry so the next command must find it on disk."""
    from mvbench import layouts

    layouts.LAYOUTS._layouts.pop(name, None)
    layouts._COHORT_FOLDERS.clear()
    assert name not in layouts.LAYOUTS


@pytest.fixture(scope="module")
def anipose_cohort(small_cohort, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("anipose")
    rec = next(r for r in small_cohort.recordings if r.session.role == "heldout")
    rig0 = rec.session.rig()
    rig = Rig([c.replace(name=chr(ord("A") + i)) for i, c in enumerate(rig0.cameras)])
    world = load_ground_truth(rec.ground_truth_path)["keypoints_3d"][:N_FRAMES]
    from mvbench.layouts import LAYOUTS

    world = world[:, LAYOUTS["goliath308"].indices(BODYPARTS)]
    px = rig.project(world)
    proj = tmp / "infants"
    (proj / "session1" / "calibration").mkdir(parents=True)
    (proj / "session1" / "pose-2d").mkdir()
    (proj / "config.toml").write_text(
        'project = "infants"\nnesting = 1\n[triangulation]\ncam_regex = "-cam([A-Z])$"\n'
    )
    write_rig(rig, proj / "session1" / "calibration" / "calibration.toml")
    for c, cam in enumerate(rig.names):
        like = np.full(px.shape[1:3], 0.95)
        like[5, 2] = 0.0  # a missed bodypart: DLC still writes a position, the likelihood says it is gone
        _dlc_frame(px[c], like).to_csv(proj / "session1" / "pose-2d" / f"trial1-cam{cam}.csv")
    out = tmp / "cohort"
    assert main(["import", "anipose", str(proj), "--out", str(out), "--fps", "50"]) == 0
    return tmp, proj, out, rig, world, px


def test_anipose_import_and_layout_file(anipose_cohort):
    from mvbench.layouts import read_layout

    _, _, out, rig, _, px = anipose_cohort
    lay = read_layout(out / "layouts" / "dlc_infants.toml")
    assert lay.keypoints == tuple(BODYPARTS)
    assert lay.flip_permutation[BODYPARTS.index("left_wrist")] == BODYPARTS.index("right_wrist")
    for c, cam in enumerate(rig.names):
        kp = read_keypoints(out / "infants" / "session1" / "trial1" / "keypoints" / "dlc" / f"{cam}.npz")
        assert kp.layout == "dlc_infants"
        np.testing.assert_array_equal(kp.frame_index, np.arange(N_FRAMES))
        np.testing.assert_allclose(
            kp.keypoints[..., :2][np.isfinite(kp.keypoints[..., 0])],
            px[c][np.isfinite(kp.keypoints[..., 0])],
            atol=1e-3,
        )
        assert np.isnan(kp.keypoints[5, 2, :2]).all() and kp.keypoints[5, 2, 2] == 0
        assert np.isfinite(kp.keypoints[..., 0]).sum() == px.shape[1] * px.shape[2] - 1


def test_user_layout_seen_by_every_command(anipose_cohort):
    """The imported bodyparts layout lives only in COHORT/layouts/: validate, triangulate, export,
    evaluate and report each find it there (the in-process registry is emptied before each)."""
    import pandas as pd

    from mvbench.triangulation import read_triangulation

    tmp, _, out, _, world, _ = anipose_cohort
    rec = out / "infants" / "session1" / "trial1"
    _forget_layout("dlc_infants")
    assert main(["validate", str(out)]) == 0
    _forget_layout("dlc_infants")
    assert main(["triangulate", str(rec), "--source", "dlc"]) == 0
    tri, meta = read_triangulation(rec / "triangulated" / "dlc.npz")
    assert meta["layout"] == "dlc_infants"
    assert np.nanmax(np.abs(tri.points - world)) < 0.05
    _forget_layout("dlc_infants")
    assert main(["export", str(rec), "--source", "dlc", "--format", "trc", "--out", str(tmp / "d.trc")]) == 0
    _forget_layout("dlc_infants")
    ev = tmp / "eval"
    assert (
        main(
            [
                "evaluate",
                str(out),
                "--model",
                "keypoints:dlc",
                "--model",
                "shift=keypoints:dlc",
                "--reference",
                "dlc",
                "--stride",
                "1",
                "--out",
                str(ev),
                "--no-progress",
            ]
        )
        == 0
    )
    r = pd.read_csv(ev / "per_recording.csv").set_index(["model", "metric"])
    assert r.loc[("dlc", "pck2_body"), "value"] == pytest.approx(1.0)
    assert r.loc[("dlc", "reproj_px"), "value"] < 0.05 and r.loc[("dlc", "reproj_px"), "n"] > 0
    _forget_layout("dlc_infants")
    assert main(["report", str(ev), "--baseline", "dlc", "--out", str(tmp / "report")]) == 0
    assert (tmp / "report" / "index.md").exists()


def test_dlc_h5_needs_pytables_or_reads(anipose_cohort, tmp_path):
    from mvbench.errors import InputError
    from mvbench.interop.anipose import read_dlc_table

    _, _, _, _, _, px = anipose_cohort
    df = _dlc_frame(px[0], 0.9)
    try:
        import tables  # noqa: F401
    except ModuleNotFoundError:
        (tmp_path / "a.h5").write_bytes(b"\x89HDF\r\n\x1a\n")
        with pytest.raises(InputError, match="pip install tables"):
            read_dlc_table(tmp_path / "a.h5")
        return
    df.to_hdf(tmp_path / "a.h5", key="df_with_missing")
    got = read_dlc_table(tmp_path / "a.h5")
    assert got.scorer.startswith("DLC_") and got.bodyparts == BODYPARTS and got.individuals == []
    np.testing.assert_allclose(got.values[:, 0, 1, 0], px[0][:, 1, 0])


# ---- real data: the Pose2Sim 0.4.15 demo trial (pip install --no-deps pose2sim==0.4.15) ----------------


@pytest.mark.slow
def test_real_pose2sim_demo_trial(tmp_path):
    """Pose2Sim's own demo (4 cameras, 60 fps, OpenPose BODY_25B JSON, Qualisys calibration in metres,
    two people in two cameras): import → validate → triangulate → export TRC, then Pose2Sim's own
    TRC of the trial scored against ours with the trc: source. The import keeps every person
    (``test_import_people.py``); triangulate associates them and follows the person seen most of
    the two alike in size (the demo's subject, in all four cameras; the other is a bystander in
    two), with a warning."""
    import shutil

    import pandas as pd

    from mvbench.interop.trc import read_trc

    demo = tmp_path / "Demo"
    src = pose2sim_demo()
    shutil.copytree(src, demo, ignore=shutil.ignore_patterns("*.png", "*.jpg", "*.vtp", "*.osim"))
    out = tmp_path / "cohort"
    assert main(["import", "pose2sim", str(demo), "--out", str(out)]) == 0
    sess = out / "Demo" / "session"
    assert main(["validate", str(out)]) == 0
    assert main(["triangulate", str(sess), "--source", "openpose"]) == 0
    tracks = pd.read_csv(sess / "Demo" / "triangulated" / "openpose.tracks.csv").set_index("track")
    assert tracks.loc[tracks["subject"] == 1, "cameras"].item() > 3.5  # the subject, not the bystander
    assert (
        main(
            [
                "export",
                str(sess / "Demo"),
                "--source",
                "openpose",
                "--format",
                "trc",
                "--up",
                "y",
                "--out",
                str(tmp_path / "ours.trc"),
            ]
        )
        == 0
    )
    ours, theirs = read_trc(tmp_path / "ours.trc"), read_trc(demo / "opensim" / "Balancing_for_IK.trc")
    assert ours.units == "m" and ours.rate == 60.0 and len(ours.frame_index) == 100
    shared = [n for n in theirs.names if n in ours.names]
    assert len(shared) == 21
    a = ours.points[:, [ours.names.index(n) for n in shared]]
    b = theirs.points[:, [theirs.names.index(n) for n in shared]]
    dist_mm = np.nanmedian(np.linalg.norm(a - b, axis=-1)) * 1000
    assert dist_mm < 60  # same axes, same metres: the two tools' 3D agree to a few cm (measured 27 mm)
    ev = tmp_path / "eval"
    trc = demo / "opensim" / "Balancing_for_IK.trc"
    assert (
        main(
            [
                "evaluate",
                str(out),
                "--model",
                f"pose2sim=trc:{trc}:up=y",
                "--reference",
                "openpose",
                "--stride",
                "1",
                "--out",
                str(ev),
                "--no-progress",
            ]
        )
        == 0
    )
    r = pd.read_csv(ev / "per_recording.csv").set_index(["model", "metric"])
    assert 5 < r.loc[("pose2sim", "pa_mpjpe_core11_mm"), "value"] < 60
