"""SAM 3D Body's heads and the MHR body (distill.sam3dbody): checkpoint loading with the real key
names and shapes, the cont → MHR parameter mapping, the camera head, and the MHR body in the
trainer and in ``mvbench evaluate`` (base and a trained run)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from distill import mhr, sam3dbody as s3d, sam3dbody_head as s3h

D, HID = 1024, 128  # SAM 3D Body: DECODER.DIM = 1024, MLP_CHANNEL_DIV_FACTOR = 8


def write_checkpoint(path, V, J, seed=0, with_kp_map=True):
    """A SAM 3D Body-style safetensors state dict with the real key names (and unrelated keys)."""
    from safetensors.numpy import save_file

    rng = np.random.default_rng(seed)
    f = np.float32
    init_pose = s3d.zero_pose_init()
    init_pose[266:339] = rng.normal(0, 0.3, 73)  # some identity / scale in the base prediction
    sd = {
        "backbone.patch_embed.proj.weight": rng.normal(size=(8, 3, 4, 4)).astype(f),  # ignored
        "head_pose.proj.layers.0.0.weight": rng.normal(0, 1 / np.sqrt(D), (HID, D)).astype(f),
        "head_pose.proj.layers.0.0.bias": rng.normal(0, 0.1, HID).astype(f),
        "head_pose.proj.layers.1.weight": rng.normal(0, 0.02, (519, HID)).astype(f),
        "head_pose.proj.layers.1.bias": np.zeros(519, f),
        "head_camera.proj.layers.0.0.weight": rng.normal(0, 1 / np.sqrt(D), (HID, D)).astype(f),
        "head_camera.proj.layers.0.0.bias": np.zeros(HID, f),
        "head_camera.proj.layers.1.weight": rng.normal(0, 0.01, (3, HID)).astype(f),
        "head_camera.proj.layers.1.bias": np.zeros(3, f),
        "init_pose.weight": init_pose[None].astype(f),
        # s < 0: SAM 3D Body flips s; a ~0.5 m body filling the crop (2 / s' = 0.5 m)
        "init_camera.weight": np.array([[-4.0, 0.0, 0.0]], f),
        "head_pose.scale_mean": rng.normal(0, 0.05, 68).astype(f),
        "head_pose.scale_comps": rng.normal(0, 0.05, (28, 68)).astype(f),
        "head_pose.hand_pose_mean": s3d.zero_pose_init()[:54] * 0
        + np.tile([1, 0, 0, 0, 1, 0], 9)[:54].astype(f),
        "head_pose.hand_pose_comps": np.eye(54, dtype=f),
        "head_pose.hand_joint_idxs_left": np.arange(68, 95).astype(np.int64),
        "head_pose.hand_joint_idxs_right": np.arange(95, 122).astype(np.int64),
        "head_pose.faces": np.zeros((4, 3), np.int64),
    }
    if with_kp_map:
        km = np.zeros((308, V + J), f)
        km[np.arange(308), rng.integers(0, V + J, 308)] = 1.0
        km[np.arange(308), rng.integers(0, V, 308)] += 0.5
        sd["head_pose.keypoint_mapping"] = km
    save_file(sd, str(path))
    return sd


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    d = tmp_path_factory.mktemp("s3d")
    a = mhr.make_synthetic_asset(seed=1, sizes=mhr.SyntheticSizes(n_joints=12, n_vertices=260, n_keypoints=0))
    mhr.save_asset(a, d / "mhr_small.npz")
    sd = write_checkpoint(d / "sam3dbody.safetensors", 260, 12)
    return d, a, sd


def test_checkpoint_keys_map_to_the_heads(assets):
    d, _, sd = assets
    head, buf = s3h.load_checkpoint(d / "sam3dbody.safetensors")
    assert head.token_dim == D and head.hidden == HID and len(head.pose) == 2 and len(head.camera) == 2
    tok = np.random.default_rng(3).normal(size=D).astype(np.float32)
    relu = lambda x: np.maximum(x, 0)  # noqa: E731
    pose = (
        sd["init_pose.weight"][0]
        + sd["head_pose.proj.layers.1.weight"]
        @ relu(sd["head_pose.proj.layers.0.0.weight"] @ tok + sd["head_pose.proj.layers.0.0.bias"])
        + sd["head_pose.proj.layers.1.bias"]
    )
    cam = sd["init_camera.weight"][0] + sd["head_camera.proj.layers.1.weight"] @ relu(
        sd["head_camera.proj.layers.0.0.weight"] @ tok + sd["head_camera.proj.layers.0.0.bias"]
    )
    out = np.asarray(head(jnp.asarray(tok)))
    np.testing.assert_allclose(out, np.concatenate([pose, cam]), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(buf.scale_comps, sd["head_pose.scale_comps"])
    np.testing.assert_array_equal(buf.hand_joint_idxs_right, sd["head_pose.hand_joint_idxs_right"])
    back = s3h.head_state_dict(head, buf)
    for k, v in back.items():
        np.testing.assert_array_equal(v, sd[k], err_msg=k)


def test_bad_checkpoint_is_an_input_error(tmp_path):
    from safetensors.numpy import save_file

    from mvbench.errors import InputError

    save_file({"init_pose.weight": np.zeros((1, 519), np.float32)}, str(tmp_path / "x.safetensors"))
    with pytest.raises(InputError, match="not a SAM 3D Body checkpoint"):
        s3h.load_checkpoint(tmp_path / "x.safetensors")
    with pytest.raises(InputError, match="not found"):
        s3h.load_checkpoint(tmp_path / "missing.safetensors")


def _euler_to_6d(e):
    R = Rotation.from_euler("xyz", e).as_matrix()  # extrinsic xyz = Rz Ry Rx, MHR's XYZ Euler
    return np.concatenate([R[..., :, 0], R[..., :, 1]], -1)


def test_body_cont_to_model_params():
    rng = np.random.default_rng(0)
    truth = np.zeros(133)
    truth[s3d.BODY_3DOF.reshape(-1)] = rng.uniform(-1.2, 1.2, s3d.BODY_3DOF.size)
    truth[s3d.BODY_1DOF] = rng.uniform(-3.0, 3.0, s3d.BODY_1DOF.size)
    truth[s3d.BODY_TRANS] = rng.normal(size=6)
    cont = np.concatenate(
        [
            _euler_to_6d(truth[s3d.BODY_3DOF]).reshape(-1) * 1.7,  # 6D need not be unit
            np.stack([np.sin(truth[s3d.BODY_1DOF]), np.cos(truth[s3d.BODY_1DOF])], -1).reshape(-1) * 0.8,
            truth[s3d.BODY_TRANS],
        ]
    )
    assert cont.shape == (260,)
    got = np.asarray(s3d.body_cont_to_params(jnp.asarray(cont)))
    want = truth.copy()
    want[s3d.BODY_HAND] = 0
    want[130:] = 0
    np.testing.assert_allclose(got, want, atol=1e-5)
    # hands: 16 joints, 27 angles
    h_truth = rng.uniform(-1, 1, 27)
    pieces, mi = [], 0
    for k in s3d.HAND_DOFS:
        if k == 3:
            pieces.append(_euler_to_6d(h_truth[mi : mi + 3]))
        else:
            pieces.append(
                np.stack([np.sin(h_truth[mi : mi + k]), np.cos(h_truth[mi : mi + k])], -1).reshape(-1)
            )
        mi += k
    np.testing.assert_allclose(
        np.asarray(s3d.hand_cont_to_params(jnp.asarray(np.concatenate(pieces)))), h_truth, atol=1e-5
    )
    # the zero-pose init decodes to all-zero angles
    np.testing.assert_allclose(
        np.asarray(s3d.body_cont_to_params(jnp.asarray(s3d.zero_pose_init()[6:266]))), 0, atol=1e-6
    )


@pytest.mark.parametrize("centre", ["intrinsics", "image"])
def test_camera_head_matches_the_full_image_formula(centre):
    """SAM 3D Body's perspective_projection in full-image terms equals the crop-camera resolution,
    about the principal point (``USE_INTRIN_CENTER: true``) or the image centre W/2, H/2 (false),
    with the principal point 140 px right of and 70 px above the image centre."""
    from distill.crop import CropCamera

    Wf, Hf = 1920, 1080
    f = np.hypot(Wf, Hf)  # SAM 3D Body's default focal length
    K = np.array([[f, 0, Wf / 2 + 140.5], [0, f, Hf / 2 - 69.75], [0, 0, 1.0]])
    crop = CropCamera.from_bbox([700, 200, 1000, 800], K, size=(256, 192))
    raw = np.zeros(522, np.float32)
    raw[519:] = [-3.0, 0.05, -0.02]
    head = s3h.SAM3DHead([], [], jnp.zeros(519), jnp.zeros(3), centre=centre)
    c = jnp.asarray(s3h.image_centre_in_crop(crop, (Wf, Hf)), jnp.float32)
    resolve = jax.jit(lambda q, Kc, cc: head.resolve_camera(q, Kc, (256, 192), image_centre=cc))
    p = np.asarray(resolve(jnp.asarray(raw), jnp.asarray(crop.K, jnp.float32), c), np.float64)
    tz_mm = np.exp(p[521])
    t_mm = np.array([p[519] * tz_mm, p[520] * tz_mm, tz_mm])
    # full-image formula (camera_head.py): s, ty flipped; bbox_size = box width; box centre vs the centre
    s, tx, ty = 3.0, 0.05, 0.02
    x0, y0, w, h = crop.box
    bs = w * s
    px, py = (K[0, 2], K[1, 2]) if centre == "intrinsics" else (Wf / 2, Hf / 2)
    want_m = np.array([tx + 2 * (x0 + w / 2 - px) / bs, ty + 2 * (y0 + h / 2 - py) / bs, 2 * f / bs])
    np.testing.assert_allclose(t_mm, 1000 * want_m, rtol=1e-4)
    # the two settings differ by 2 (p_intrinsics − p_image) / bs in x/z-units: ~0.19 m here
    other = (Wf / 2, Hf / 2) if centre == "intrinsics" else (K[0, 2], K[1, 2])
    assert abs(want_m[0] - (tx + 2 * (x0 + w / 2 - other[0]) / bs)) > 0.15


def test_camera_centre_setting_is_read_checked_and_required(tmp_path):
    """load_checkpoint takes the centre from model_config.yaml (beside the checkpoint or one folder
    up; SAM 3D Body's default false where the key is absent), else the released config's
    'intrinsics'; an explicit centre wins; 'image' without the image centre is an InputError."""
    from mvbench.errors import InputError

    ck = tmp_path / "w" / "model.safetensors"
    ck.parent.mkdir()
    write_checkpoint(ck, 20, 5, with_kp_map=False)
    assert s3h.load_checkpoint(ck)[0].centre == s3h.DEFAULT_CENTRE == "intrinsics"
    cases = [
        ("MODEL:\n  DECODER:\n    USE_INTRIN_CENTER: false\n", "image"),
        ("MODEL:\n  DECODER:\n    USE_INTRIN_CENTER: true\n", "intrinsics"),
        ("MODEL:\n  DECODER:\n    DIM: 1024\n", "image"),
    ]
    for where in (ck.parent, tmp_path):
        for text, want in cases:
            (where / "model_config.yaml").write_text(text)
            assert s3h.load_checkpoint(ck)[0].centre == want
        (where / "model_config.yaml").unlink()
    assert s3h.load_checkpoint(ck, centre="image")[0].centre == "image"
    with pytest.raises(InputError, match="camera centre"):
        s3h.load_checkpoint(ck, centre="principal")
    (ck.parent / "model_config.yaml").write_text("MODEL:\n  DECODER:\n    USE_INTRIN_CENTER: 1.5\n")
    with pytest.raises(InputError, match="USE_INTRIN_CENTER"):
        s3h.load_checkpoint(ck)
    head = s3h.SAM3DHead([], [], jnp.zeros(519), jnp.zeros(3), centre="image")
    with pytest.raises(InputError, match="image centre"):
        head.resolve_camera(jnp.zeros(522), jnp.eye(3), (64, 48))


def test_camera_centre_travels_with_the_checkpoint_and_the_token_cache(tmp_path):
    """The distillation checkpoint stores the head's centre and puts it back on the head it is
    read into; the SAM 3D Body token cache records the centre and the frame size, and refuses to
    merge frames made with the other centre."""
    import types

    from distill.checkpoint import Checkpoint, CheckpointSpec, save_checkpoint
    from distill.features.sam3dbody import CameraRecord, write_cache
    from mvbench.errors import InputError

    trained = s3h.synthetic_head(token_dim=16, seed=3, centre="image")
    path = save_checkpoint(
        tmp_path / "c.npz",
        head=trained,
        opt_state=None,
        step=7,
        spec=CheckpointSpec(config_text="", layout_json="{}", token_dim=16, hidden=2),
    )
    ck = Checkpoint(path)
    assert ck.camera_centre == "image"
    back = ck.head(s3h.synthetic_head(token_dim=16, seed=4))  # a like-head with the default centre
    assert back.centre == "image"
    np.testing.assert_array_equal(np.asarray(back.init_camera), np.asarray(trained.init_camera))

    rec = types.SimpleNamespace(name="rec", session=types.SimpleNamespace(subject="s01", name="day1"))
    args = (np.zeros((2, 522), np.float32), np.array([[0, 0, 10, 20], [1, 1, 11, 21]], np.float32), np.eye(3))
    out = write_cache(
        tmp_path / "tok",
        rec,
        "cam01",
        np.array([0, 10]),
        np.ones((2, 4)),
        *args[:2],
        CameraRecord(args[2], "image", (640, 480)),
    )
    with np.load(out) as z:
        assert str(z["cam_centre"]) == "image" and z["image_wh"].tolist() == [640, 480]
    write_cache(
        tmp_path / "tok",
        rec,
        "cam01",
        np.array([20]),
        np.ones((1, 4)),
        args[0][:1],
        args[1][:1],
        CameraRecord(args[2], "image", (640, 480)),
    )
    with pytest.raises(InputError, match="camera centre"):
        write_cache(
            tmp_path / "tok",
            rec,
            "cam01",
            np.array([30]),
            np.ones((1, 4)),
            args[0][:1],
            args[1][:1],
            CameraRecord(args[2], "intrinsics", (640, 480)),
        )
    with np.load(out) as z:
        assert z["frame_index"].tolist() == [0, 10, 20]


def test_joint_rotations_are_returned_in_the_camera_frame(assets):
    """MHRBody returns MHR's world joint rotations in the camera frame, diag(1, −1, −1)·R (the
    frame its y/z-flipped vertices are in), where the official head returns R unflipped: a vector
    between two posed vertices maps like the rotations do."""
    d, a, sd = assets
    head, buf = s3h.load_checkpoint(d / "sam3dbody.safetensors")
    with jax.enable_x64(True):
        body = s3d.load_body_spec(d / "mhr_small.npz", buf, dtype=jnp.float64)
        rng = np.random.default_rng(9)
        params = jnp.asarray(
            np.concatenate([s3d.zero_pose_init() + rng.normal(0, 0.3, 519), [0.1, 0.0, np.log(3000.0)]])
        )
        out, ref = jax.jit(lambda q: (body.forward(q), mhr.forward(body.asset, *body.model_params(q))))(
            params
        )
    Dg = np.diag([1.0, -1.0, -1.0])
    R_cam, R_mhr = np.asarray(out.joint_rotations), np.asarray(ref.joint_rotations)
    np.testing.assert_allclose(R_cam, Dg @ R_mhr, atol=1e-12)
    assert np.abs(R_cam - R_mhr).max() > 0.5  # not the unflipped rotations
    # camera-frame vertex differences = 10 · D · (MHR-frame differences): the same D as the rotations
    dv_cam = np.asarray(out.vertices[1:] - out.vertices[:1])
    dv_mhr = np.asarray(ref.vertices[1:] - ref.vertices[:1])
    np.testing.assert_allclose(dv_cam, 10.0 * dv_mhr @ Dg.T, atol=1e-9)


def test_mhr_body_forward_matches_reference(assets):
    from helpers import mhr_reference_forward

    d, a, sd = assets
    head, buf = s3h.load_checkpoint(d / "sam3dbody.safetensors")
    with jax.enable_x64(True):
        body = s3d.load_body_spec(d / "mhr_small.npz", buf, dtype=jnp.float64)
        rng = np.random.default_rng(5)
        params = np.concatenate(
            [s3d.zero_pose_init() + rng.normal(0, 0.2, 519), [0.02, -0.01, np.log(2500.0)]]
        )
        identity, theta, expr = (np.asarray(x) for x in body.model_params(jnp.asarray(params)))
        out = body.forward(jnp.asarray(params))
        a64 = {
            k: (v.astype(np.float64) if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v)
            for k, v in a.items()
        }
        v_cm, j_cm = mhr_reference_forward(a64, identity, theta, expr)
    assert np.all(expr == 0) and theta.shape == (204,)
    np.testing.assert_allclose(
        theta[136:],
        sd["head_pose.scale_mean"] + params[311:339] @ sd["head_pose.scale_comps"],
        rtol=1e-5,
        atol=1e-6,
    )
    t = np.array([0.02 * 2500, -0.01 * 2500, 2500.0])
    flip = np.array([10.0, -10.0, -10.0])
    np.testing.assert_allclose(np.asarray(out.vertices), v_cm * flip + t, atol=1e-4)
    km = sd["head_pose.keypoint_mapping"].astype(np.float64)
    kp_want = (km @ np.concatenate([v_cm, j_cm])) * flip + t
    np.testing.assert_allclose(np.asarray(out.keypoints), kp_want, atol=1e-4)
    assert out.keypoints.shape == (308, 3)


def test_mhr_body_is_differentiable(assets):
    d, _, _ = assets
    head, buf = s3h.load_checkpoint(d / "sam3dbody.safetensors")
    body = s3d.load_body_spec(d, buf)
    tok = jnp.asarray(np.random.default_rng(0).normal(size=D), jnp.float32)
    K = jnp.asarray([[300.0, 0, 23.5], [0, 300.0, 31.5], [0, 0, 1]])

    def loss(h):
        p = h.resolve_camera(h(tok), K, (64, 48))
        return jnp.sum(body.forward(p).keypoints[:, :2] ** 2)

    g = jax.jit(jax.grad(loss))(head)
    leaves = jax.tree_util.tree_leaves(g)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in leaves)
    assert float(jnp.abs(g.pose[-1].weight).sum()) > 0 and float(jnp.abs(g.camera[-1].weight).sum()) > 0


#: the principal point's offset from the image centre (W/2, H/2) per camera of ``centre_cohort``, px
PP_OFFSET = {"cam01": (0.0, 0.0), "cam02": (64.5, -40.25)}
CENTRES_CFG = ("auto", "intrinsics", "image")


@pytest.fixture(scope="module")
def centre_cohort(assets, tmp_path_factory):
    """A training and a held-out infant (1 recording, 2 cameras, 20 frames) with cached 1024-wide
    tokens, the calibration's principal point put at the image centre (cam01) and off it
    (cam02, :data:`PP_OFFSET`), and an MHR + SAM 3D Body trainer config per ``[model]
    camera_centre`` (:data:`CENTRES_CFG`): ``{centre: (cfg, path)}``."""
    from distill.config import dump_config
    from distill.demo import demo_config
    from distill.features import write_tokens
    from mvbench.calibfiles import write_rig
    from mvbench.camera import Rig
    from mvbench.cohort import load_cohort
    from mvbench.synth import SynthConfig, write_cohort

    d, _, _ = assets
    root = tmp_path_factory.mktemp("centre")
    cohort = root / "cohort"
    write_cohort(
        cohort,
        SynthConfig(subjects=1, train_subjects=1, frames=20, cameras=2, recordings_per_session=1, seed=8),
        overwrite=True,
    )
    rng = np.random.default_rng(1)
    for session in load_cohort(cohort).sessions:
        cams = []
        for cam in session.rig():
            K = np.array(cam.K, np.float64)
            K[:2, 2] = np.asarray(cam.size, np.float64) / 2 + PP_OFFSET[cam.name]
            cams.append(cam.replace(K=K))
        write_rig(Rig(cams, session.rig().metadata), session.calibration_path)
        for rec in session.recordings:
            for cam in cams:
                tok = rng.normal(size=(20, D)).astype(np.float32)
                write_tokens(root / "tokens", rec, cam.name, np.arange(20), tok)
    cfgs = {}
    for centre in CENTRES_CFG:
        model = {
            "body": f"mhr:{d / 'mhr_small.npz'}",
            "head": f"sam3dbody:{d / 'sam3dbody.safetensors'}",
            "camera_centre": centre,
        }
        cfg = demo_config(
            cohort,
            model=model,
            data={
                "features": f"cached:{root / 'tokens'}",
                "crop_hw": [32, 24],
                "roles": ["train", "heldout"],
            },  # the held-out infant has both cameras
            gate={"min_mask_px": 0},
        ).absolute()
        path = root / f"train_{centre}.toml"
        path.write_text(dump_config(cfg))
        cfgs[centre] = (cfg, path)
    return load_cohort(cohort), cfgs


def _closed_form(head, batch, p_full):
    """SAM 3D Body's ``perspective_projection`` in full-image px (the module docstring's formula),
    the crop box recovered from the crop intrinsics: ``[B, 522]`` about the camera centre ``p_full [B, 2]``."""
    raw = jax.vmap(head)(batch["tokens"])
    K, Kf = batch["K"], batch["K_full"]
    Hc, Wc = batch["mask"].shape[-2:]
    w = Kf[:, 0, 0] * Wc / K[:, 0, 0]  # box width, full px (one scale on both axes)
    x0 = Kf[:, 0, 2] - (K[:, 0, 2] + 0.5) * w / Wc
    y0 = Kf[:, 1, 2] - (K[:, 1, 2] + 0.5) * w / Wc
    s, tx, ty = -raw[:, 519], raw[:, 520], -raw[:, 521]
    bs = w * s
    tz = 2.0 * Kf[:, 0, 0] / bs
    x = tx + 2.0 * (x0 + w / 2 - p_full[:, 0]) / bs
    y = ty + 2.0 * (y0 + w * Hc / Wc / 2 - p_full[:, 1]) / bs
    return raw.at[:, 519:].set(jnp.stack([x / tz, y / tz, jnp.log(1000.0 * tz)], -1))


@pytest.mark.slow
def test_training_step_resolves_the_camera_about_the_configured_centre(centre_cohort):
    """A training step (loader batch → make_train_step) with ``[model] camera_centre = "image"``
    and with ``"intrinsics"``: each one's loss is the closed form's about that centre; off-centre
    (cam02) the translations differ by ``2 (principal point − image centre) / (box width · s)`` and
    so do the steps, with the principal point at the image centre (cam01) the steps are the same."""
    import itertools

    import optax

    from distill import components
    from distill.loader import OnlineLoader, stack
    from distill.losses import TeacherLabels, compute_losses
    from distill.step import BATCH_KEYS, LABEL_FIELDS, make_train_step

    cohort, cfgs = centre_cohort
    cfg = cfgs["image"][0]
    heads = {c: components.base_head_for(cfgs[c][0]) for c in ("intrinsics", "image")}
    assert {c: h.centre for c, h in heads.items()} == {"intrinsics": "intrinsics", "image": "image"}
    assert components.base_head_for(cfgs["auto"][0]).centre == "intrinsics"  # no model_config.yaml here
    body = components.student_body(cfg)
    loader = OnlineLoader(cfg, cohort, components.make_teacher(cfg), components.make_features(cfg, body))
    rig = cohort.sessions[0].rig()
    step = make_train_step(cfg.loss, optax.sgd(1.0))  # update = −gradient

    @jax.jit
    def reference(batch, p_full):
        params = _closed_form(heads["intrinsics"], batch, p_full)
        labels = TeacherLabels(*(batch[k] for k in LABEL_FIELDS))
        terms = jax.vmap(lambda p, K, Kf, dd, lab: compute_losses(body, p, K, lab, cfg.loss, lens=(Kf, dd)))(
            params, batch["K"], batch["K_full"], batch["dist"], labels
        )
        return jnp.mean(terms["total"]), params

    for cam in ("cam01", "cam02"):
        key = next(k for k in loader._info if cam in loader._info[k].bbox)
        made = (loader.make_sample(key, cam, int(f), None)[0] for f in loader._info[key].bbox[cam][0])
        samples = list(itertools.islice((s for s in made if s is not None), 2))
        assert len(samples) == 2, cam
        batch = {k: jnp.asarray(v) for k, v in stack(samples).items() if k in BATCH_KEYS}
        # the loader's image centre: the calibration's (W/2, H/2) through the crop's affine map K·K_full⁻¹
        A = np.asarray(batch["K"], np.float64) @ np.linalg.inv(np.asarray(batch["K_full"], np.float64))
        W, H = rig[cam].size
        want = (A @ [W / 2, H / 2, 1.0])[:, :2]
        np.testing.assert_allclose(np.asarray(batch["image_centre"]), want, atol=1e-3)
        centre_full = {
            "intrinsics": batch["K_full"][:, :2, 2],
            "image": jnp.asarray([[W / 2, H / 2]] * 2, jnp.float32),
        }
        out = {}
        for c, h in heads.items():
            one = jax.tree_util.tree_map(lambda x: x[None], batch)  # [A = 1, B, ...]
            new, _, terms = step(h, optax.sgd(1.0).init(h), body, one)
            total, params = reference(batch, centre_full[c])
            assert float(terms["total"]) == pytest.approx(float(total), rel=1e-4), (cam, c)
            out[c] = jax.tree_util.tree_leaves(new), float(terms["total"]), np.asarray(params, np.float64)
        # image − intrinsics translation, mm (z is the same)
        t = {c: out[c][2][:, 519:521] * np.exp(out[c][2][:, 521:522]) for c in out}
        dt = t["image"] - t["intrinsics"]
        moved = [
            np.abs(np.asarray(a) - np.asarray(b)).max() for a, b in zip(out["image"][0], out["intrinsics"][0])
        ]
        if cam == "cam01":
            np.testing.assert_allclose(dt, 0.0, atol=1e-2)
            assert out["image"][1] == pytest.approx(out["intrinsics"][1], rel=1e-5)
            for a, b in zip(out["image"][0], out["intrinsics"][0]):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
        else:
            assert np.all(np.abs(dt) > 10.0) and np.all(np.sign(dt) == np.sign(PP_OFFSET[cam]))
            assert abs(out["image"][1] - out["intrinsics"][1]) > 1e-3 * abs(out["intrinsics"][1])
            assert max(moved) > 1e-4


def test_model_sources_resolve_the_camera_about_the_configured_and_the_recorded_centre(
    centre_cohort, assets, tmp_path
):
    """``base`` with ``[model] camera_centre = "image"`` and ``"intrinsics"``: camera-frame keypoints
    that differ by the closed form's translation ``2 (principal point − image centre) / (box width · s)``
    where the principal point is off-centre (cam02), the same where it is the image centre (cam01).
    A checkpoint scored as a model source resolves about the centre it recorded, whatever its
    config's ``auto`` gives now; ``auto`` follows the SAM 3D Body checkpoint's model_config.yaml."""
    import shutil

    from distill import components
    from distill.checkpoint import CheckpointSpec, save_run_checkpoint
    from distill.config import dump_config
    from distill.crop import CropCamera
    from distill.model_source import base_source, checkpoint_source

    cohort, cfgs = centre_cohort
    rec = cohort.subject("infant01").recordings[0]
    frames = np.arange(0, 20, 5)
    src = {c: base_source(str(cfgs[c][1])) for c in ("intrinsics", "image")}
    assert src["image"].fingerprint(rec) != src["intrinsics"].fingerprint(rec)
    kp = {}
    for cam in ("cam01", "cam02"):
        a, b = (src[c].predict(rec, cam, frames) for c in ("intrinsics", "image"))
        kp[cam] = b
        assert a.frame_index.tolist() == b.frame_index.tolist() and len(a.frame_index) >= 3
        d = b.keypoints_3d.astype(np.float64) - a.keypoints_3d
        if cam == "cam01":
            np.testing.assert_allclose(d, 0.0, atol=0.05)
            np.testing.assert_allclose(b.keypoints, a.keypoints, atol=1e-3)
            continue
        K = np.asarray(rec.session.rig()[cam].K)
        tok = src["image"].features.tokens(rec, cam, a.frame_index, a.bbox)
        s = -np.asarray(jax.vmap(src["image"].head)(jnp.asarray(tok)))[:, 519]
        w = np.array([CropCamera.from_bbox(bb, K, size=(32, 24)).box[2] for bb in a.bbox.astype(np.float64)])
        want_mm = 1000.0 * 2.0 * np.asarray(PP_OFFSET[cam]) / (w * s)[:, None]
        np.testing.assert_allclose(
            d[..., :2], np.broadcast_to(want_mm[:, None], d[..., :2].shape), rtol=1e-4, atol=0.05
        )
        np.testing.assert_allclose(d[..., 2], 0.0, atol=0.05)
        assert np.all(np.abs(want_mm[:, 0]) > 20.0)
        assert np.nanmedian(np.linalg.norm(b.keypoints[..., :2] - a.keypoints[..., :2], axis=-1)) > 5.0

    # a run that recorded "image" (its SAM 3D Body checkpoint's yaml said so then), scored with a
    # config whose "auto" now gives "intrinsics"
    for c in ("image", "intrinsics"):
        h = src[c].head
        save_run_checkpoint(
            tmp_path / c,
            head=h,
            opt_state=None,
            step=1,
            spec=CheckpointSpec(
                config_text=dump_config(cfgs["auto"][0]),
                layout_json=h.layout.to_json(),
                token_dim=h.token_dim,
                hidden=h.hidden,
            ),
        )
    ck = {c: checkpoint_source(tmp_path / c) for c in ("image", "intrinsics")}
    assert {c: s.head.centre for c, s in ck.items()} == {"image": "image", "intrinsics": "intrinsics"}
    assert ck["image"].fingerprint(rec) != ck["intrinsics"].fingerprint(rec)
    for cam in ("cam01", "cam02"):
        np.testing.assert_array_equal(
            ck["image"].predict(rec, cam, frames).keypoints_3d, kp[cam].keypoints_3d
        )

    d, _, _ = assets
    w_dir = tmp_path / "w"
    w_dir.mkdir()
    shutil.copy(d / "sam3dbody.safetensors", w_dir / "model.safetensors")
    (w_dir / "model_config.yaml").write_text("MODEL:\n  DECODER:\n    USE_INTRIN_CENTER: false\n")
    spec = f"sam3dbody:{w_dir / 'model.safetensors'}"
    assert components.base_head_for(cfgs["auto"][0].replace(model={"head": spec})).centre == "image"
    assert (
        components.base_head_for(cfgs["intrinsics"][0].replace(model={"head": spec})).centre == "intrinsics"
    )


@pytest.fixture(scope="module")
def mhr_run(assets, tmp_path_factory):
    """A 2-update run of the trainer with the MHR body and SAM 3D Body's head (its ``image`` camera
    centre) on cached tokens."""
    from distill.config import dump_config
    from distill.demo import demo_config
    from distill.features import write_tokens
    from distill.train import train
    from mvbench.cohort import load_cohort
    from mvbench.synth import SynthConfig, write_cohort

    d, _, _ = assets
    root = tmp_path_factory.mktemp("mhr_run")
    cohort = root / "cohort"
    write_cohort(
        cohort,
        SynthConfig(subjects=1, train_subjects=2, frames=40, cameras=2, recordings_per_session=1, seed=8),
        overwrite=True,
    )
    rng = np.random.default_rng(0)
    for subject in load_cohort(cohort).subjects:
        for rec in subject.recordings:
            for cam in rec.session.rig().names:
                fi = np.arange(40)
                write_tokens(root / "tokens", rec, cam, fi, rng.normal(size=(40, D)).astype(np.float32))
    cfg = demo_config(
        cohort,
        model={
            "body": f"mhr:{d / 'mhr_small.npz'}",
            "head": f"sam3dbody:{d / 'sam3dbody.safetensors'}",
            "camera_centre": "image",
        },  # SAM 3D Body's code default, end to end
        data={"features": f"cached:{root / 'tokens'}", "crop_hw": [32, 24]},
        loader={"stride": 5, "recording_cap": 8},
        optim={"batch_size": 2, "steps": 2, "warmup_steps": 0, "lr": 1e-3},
        train={"val_every": 2, "val_batches": 1, "log_every": 1, "ckpt_every": 2, "progress": False},
    )
    cfg_path = root / "train.toml"
    cfg_path.write_text(dump_config(cfg.absolute()))
    res = train(cfg, root / "run")
    return root, cohort, cfg, cfg_path, res


@pytest.mark.slow
def test_trainer_keeps_shape_scale_rows_bit_identical(mhr_run):
    from distill import components
    from distill.checkpoint import Checkpoint, latest_checkpoint

    root, _, cfg, _, res = mhr_run
    base = components.base_head_for(cfg.absolute())
    assert isinstance(base, s3h.SAM3DHead) and isinstance(res.head, s3h.SAM3DHead)
    recorded = Checkpoint(latest_checkpoint(root / "run")).camera_centre
    assert base.centre == res.head.centre == recorded == "image"
    ss = np.zeros(519, bool)
    ss[266:339] = True
    for name in ("weight", "bias"):
        a, b = np.asarray(getattr(base.pose[-1], name)), np.asarray(getattr(res.head.pose[-1], name))
        assert a[ss].tobytes() == b[ss].tobytes(), name
        assert not np.array_equal(a[~ss], b[~ss]), name
    assert np.asarray(base.init_pose)[ss].tobytes() == np.asarray(res.head.init_pose)[ss].tobytes()
    assert not np.array_equal(np.asarray(base.camera[-1].weight), np.asarray(res.head.camera[-1].weight))
    assert np.isfinite(res.train_terms["total"]) and np.isfinite(res.val_terms["total"])


@pytest.mark.slow
def test_evaluate_base_and_run_with_the_mhr_body(mhr_run):
    from typer.testing import CliRunner

    from mvbench.cli import app

    root, cohort, _, cfg_path, _ = mhr_run
    out = root / "eval"
    r = CliRunner().invoke(
        app,
        [
            "evaluate",
            str(cohort),
            "--model",
            f"base=module:distill.model_source:base_source:config={cfg_path}",
            "--model",
            f"distilled={root / 'run'}",
            "--out",
            str(out),
            "--stride",
            "10",
            "--no-progress",
        ],
    )
    assert r.exit_code == 0, r.output
    import csv

    rows = list(csv.DictReader(open(out / "summary.csv")))
    models = {row["model"] for row in rows}
    assert {"base", "distilled"} <= models
    vals = [
        float(row["median"])
        for row in rows
        if row["model"] in ("base", "distilled") and row["median"] not in ("", "nan")
    ]
    assert vals and all(np.isfinite(vals))


def test_model_section_is_validated(tmp_path):
    from distill.config import Config, load_config
    from mvbench.errors import InputError

    assert Config().model.body == "procedural" and Config().model.head == "fitted"
    bad = {
        'body = "mhr:x.npz"\n': "goes with model.head",
        'body = "smplx"\nhead = "fitted"\n': "model.body must be",
        'body = "mhr:x.npz"\nhead = "sam3dbody:c.safetensors"\n': "data.features = 'synthetic'",
    }
    for text, msg in bad.items():
        p = tmp_path / "c.toml"
        p.write_text("[model]\n" + text)
        with pytest.raises(InputError, match=msg):
            load_config(p)
    p.write_text(
        '[model]\nbody = "mhr:a/x.npz"\nhead = "sam3dbody:c.safetensors"\n[data]\nfeatures = "cached:tok"\n'
    )
    cfg = load_config(p).absolute()
    assert cfg.model.body == f"mhr:{(tmp_path / 'a/x.npz').resolve()}"
    assert cfg.model.head == f"sam3dbody:{(tmp_path / 'c.safetensors').resolve()}"


def test_model_source_fingerprint_follows_the_mhr_asset_and_checkpoint_contents(centre_cohort, tmp_path):
    """An MHR asset or SAM 3D Body checkpoint replaced at the same path changes the model source's
    fingerprint (cached predictions are not reused) and the body it builds (no stale in-process cache)."""
    import shutil

    from distill import components
    from distill.config import dump_config
    from distill.demo import demo_config
    from distill.model_source import base_source

    cohort, cfgs = centre_cohort
    src_cfg = cfgs["intrinsics"][0]
    d = tmp_path / "assets"
    d.mkdir()
    shutil.copy(src_cfg.model.body.split(":", 1)[1], d / "mhr.npz")
    shutil.copy(src_cfg.model.head.split(":", 1)[1], d / "head.safetensors")
    cfg = demo_config(
        cohort.path,
        model={
            "body": f"mhr:{d / 'mhr.npz'}",
            "head": f"sam3dbody:{d / 'head.safetensors'}",
            "camera_centre": "intrinsics",
        },
        data={"features": src_cfg.data.features, "crop_hw": [32, 24], "roles": ["train", "heldout"]},
        gate={"min_mask_px": 0},
    ).absolute()
    path = tmp_path / "train.toml"
    path.write_text(dump_config(cfg))
    rec = cohort.sessions[0].recordings[0]

    def state():
        src = base_source(str(path))
        return src.fingerprint(rec), [np.asarray(x) for x in jax.tree_util.tree_leaves(src.rig)]

    fp0, body0 = state()
    assert state()[0] == fp0  # stable while nothing changes
    sizes = mhr.SyntheticSizes(n_joints=12, n_vertices=260, n_keypoints=0)
    mhr.save_asset(mhr.make_synthetic_asset(seed=5, sizes=sizes), d / "mhr.npz")
    fp1, body1 = state()
    assert fp1 != fp0
    assert any(a.shape != b.shape or not np.array_equal(a, b) for a, b in zip(body0, body1))
    assert components.asset_digest(cfg) != components.asset_digest(src_cfg)
    write_checkpoint(d / "head.safetensors", 260, 12, seed=3)
    fp2, _ = state()
    assert fp2 not in (fp0, fp1)
