"""Body model: FK, scale, skinning, keypoints vs mvbench.skeleton, params round trip, rig I/O, crop."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from distill import body, params as P
from distill.crop import CropCamera
from distill.rig_infant import adult_rig, infant_rig
from mvbench import skeleton as sk
from mvbench.lens import project_camera_frame
from mvbench.rotations import rotvec_to_matrix


@pytest.fixture(scope="module")
def rig64():
    with jax.enable_x64(True):
        rig = infant_rig(dtype=jnp.float64)
    return rig


def random_truth(rng):
    rv = rng.normal(size=(sk.N_JOINTS, 3)) * 0.4
    for j in sk.HINGE_JOINTS:
        rv[j] = sk.HINGE_AXES[j] * rng.uniform(-1.2, 1.2)
    for side in ("left", "right"):  # per-finger curl: inside the hand basis's span
        for f in ("thumb", "forefinger", "middle_finger", "ring_finger", "pinky_finger"):
            a = rng.uniform(0, 1.2)
            for p in ("mcp", "pip", "dip"):
                j = sk.JOINT_INDEX[f"{side}_{f}_{p}"]
                rv[j] = sk.HINGE_AXES[j] * a
    return rv, rng.normal(size=11) * 0.3, rng.normal(size=6)


def test_forward_reproduces_skeleton_keypoints(rig64):
    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        fwd = jax.jit(body.forward)
        for _ in range(3):
            rv, ls, ex = random_truth(rng)
            R_w = rotvec_to_matrix(rng.normal(size=3))
            t_w = rng.normal(size=3) * 100
            R_wc, t_wc = rotvec_to_matrix(rng.normal(size=3) * 0.3), np.array([20.0, -50.0, 1500.0])
            pose = sk.BodyPose(R_w[None], t_w[None], rv[None], ls, ex[None])
            kp_cam = pose.keypoints()[0] @ R_wc.T + t_wc
            pos, _ = pose.joints()
            p = P.encode(rig64, R_wc @ R_w, R_wc @ t_w + t_wc, rv, ls, ex)
            out = fwd(rig64, jnp.asarray(p))
            np.testing.assert_allclose(np.asarray(out.keypoints), kp_cam, atol=1e-4, rtol=0)
            np.testing.assert_allclose(np.asarray(out.joints), pos[0] @ R_wc.T + t_wc, atol=1e-4, rtol=0)
            # decode inverts encode
            d = P.decode(rig64, p)
            np.testing.assert_allclose(d["log_scale"], ls, atol=1e-10)
            np.testing.assert_allclose(
                rotvec_to_matrix(d["joint_rotvec"][1:]), rotvec_to_matrix(rv[1:]), atol=1e-9
            )


def test_zero_pose_is_rest_skeleton_and_mesh(rig64):
    with jax.enable_x64(True):
        out = body.forward(rig64, jnp.asarray(P.rest_params(rig64, tz_mm=1000.0)))
        rest = sk.forward_kinematics(
            np.broadcast_to(np.eye(3), (sk.N_JOINTS, 3, 3)), np.eye(3), np.zeros(3), sk.INFANT_OFFSETS
        )[0]
        np.testing.assert_allclose(np.asarray(out.joints), rest + [0, 0, 1000.0], atol=1e-9)
        np.testing.assert_allclose(
            np.asarray(out.vertices), np.asarray(rig64.template) + [0, 0, 1000.0], atol=1e-9
        )


def test_scale_lengthens_bones_without_rotating(rig64):
    with jax.enable_x64(True):
        rng = np.random.default_rng(0)
        rv, _, _ = random_truth(rng)
        p0 = P.encode(rig64, np.eye(3), np.array([0, 0, 1000.0]), rv, np.zeros(11))
        g = sk.SCALE_GROUPS.index("thigh")
        p1 = p0.copy()
        p1[rig64.layout.slice("scale")][g] = np.log(1.5)
        o0, o1 = body.forward(rig64, jnp.asarray(p0)), body.forward(rig64, jnp.asarray(p1))
        np.testing.assert_array_equal(np.asarray(o0.joint_rotations), np.asarray(o1.joint_rotations))
        for side in ("left", "right"):
            hip, knee = sk.JOINT_INDEX[f"{side}_hip"], sk.JOINT_INDEX[f"{side}_knee"]
            b0 = np.asarray(o0.joints[knee] - o0.joints[hip])
            b1 = np.asarray(o1.joints[knee] - o1.joints[hip])
            np.testing.assert_allclose(b1, 1.5 * b0, atol=1e-9)  # same direction, 1.5× length
        # a bone of another group is unchanged
        sh, el = sk.JOINT_INDEX["left_shoulder"], sk.JOINT_INDEX["left_elbow"]
        np.testing.assert_allclose(
            np.asarray(o1.joints[el] - o1.joints[sh]), np.asarray(o0.joints[el] - o0.joints[sh]), atol=1e-9
        )


def test_one_bone_skinning_is_rigid(rig64):
    """Vertices weighted fully to the left elbow move by that joint's rigid transform."""
    with jax.enable_x64(True):
        el = sk.JOINT_INDEX["left_elbow"]
        idx, w = np.asarray(rig64.skin_indices), np.asarray(rig64.skin_weights)
        rigid = np.nonzero(((idx == el) & (w > 1 - 1e-12)).any(1))[0]
        assert len(rigid) > 20
        rv = np.zeros((sk.N_JOINTS, 3))
        rv[el] = sk.HINGE_AXES[el] * 1.1
        rv[sk.JOINT_INDEX["left_shoulder"]] = [0.3, -0.2, 0.5]
        R_g = rotvec_to_matrix([0.1, 0.7, -0.2])
        out = body.forward(
            rig64, jnp.asarray(P.encode(rig64, R_g, np.array([5, 6, 900.0]), rv, np.zeros(11)))
        )
        v = np.asarray(out.vertices)[rigid]
        v_rest = np.asarray(rig64.template)[rigid]
        R, t = np.asarray(out.joint_rotations[el]), np.asarray(out.joints[el])
        J_rest = np.asarray(body.rest_joints(rig64))[el]
        np.testing.assert_allclose(v, (v_rest - J_rest) @ R.T + t, atol=1e-9)
        # pairwise distances preserved
        d0 = np.linalg.norm(v_rest[:, None] - v_rest[None], axis=-1)
        d1 = np.linalg.norm(v[:, None] - v[None], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=1e-9)


def test_keypoint_map_reproduces_named_joints(rig64):
    with jax.enable_x64(True):
        rng = np.random.default_rng(5)
        rv, ls, _ = random_truth(rng)
        out = body.forward(rig64, jnp.asarray(P.encode(rig64, np.eye(3), np.array([0, 0, 800.0]), rv, ls)))
        from mvbench.layouts import LAYOUTS

        lay = LAYOUTS["goliath308"]
        for name in (
            "left_shoulder",
            "right_elbow",
            "left_wrist",
            "right_hip",
            "left_knee",
            "right_ankle",
            "neck",
        ):
            np.testing.assert_allclose(
                np.asarray(out.keypoints[lay.index[name]]),
                np.asarray(out.joints[sk.JOINT_INDEX[name]]),
                atol=1e-9,
            )


def test_adult_rig_mean_is_adult_proportions():
    a, i = adult_rig(), infant_rig()
    assert a.layout == i.layout and a.template.shape == i.template.shape
    oa = body.forward(a, jnp.asarray(P.rest_params(a)))
    oi = body.forward(i, jnp.asarray(P.rest_params(i)))
    k, h = sk.JOINT_INDEX["left_knee"], sk.JOINT_INDEX["left_hip"]
    ratio = float(jnp.linalg.norm(oa.joints[k] - oa.joints[h]) / jnp.linalg.norm(oi.joints[k] - oi.joints[h]))
    assert ratio == pytest.approx(sk.ADULT_RATIO[sk.SCALE_GROUPS.index("thigh")], rel=1e-5)
    assert 1000 < i.template.shape[0] < 20000


def test_rig_round_trip_and_lod1_sizes(tmp_path):
    r = body.make_lod1_sized_rig()
    assert (r.n_vertices, r.faces.shape[0], r.n_joints) == (18439, 36874, 127)
    assert (r.layout.n_shape, r.layout.n_scale) == (45, 28)
    body.save_rig(r, tmp_path / "lod1.npz")
    r2 = body.load_rig(tmp_path / "lod1.npz")
    assert r2.layout == r.layout and r2.parents == r.parents and r2.dof == r.dof
    p = jnp.asarray(P.rest_params(r, 2000.0)) + 0.05 * jax.random.normal(
        jax.random.PRNGKey(0), (r.layout.size,)
    )
    fwd = jax.jit(body.forward)  # one compile serves both (same static structure)
    np.testing.assert_array_equal(np.asarray(fwd(r, p).keypoints), np.asarray(fwd(r2, p).keypoints))
    from mvbench.errors import InputError

    np.savez(tmp_path / "bad.npz", template=np.zeros((3, 3)))
    with pytest.raises(InputError):
        body.load_rig(tmp_path / "bad.npz")


def test_crop_camera_matches_resampling_geometry():
    K = np.array([[1400.0, 0, 959.5], [0, 1400.0, 539.5], [0, 0, 1]])
    cam = CropCamera.from_bbox((800, 300, 1000, 700), K)
    x0, y0, w, h = cam.box
    assert w / h == pytest.approx(0.75) and h == pytest.approx(400 * 1.25)
    assert (x0 + w / 2, y0 + h / 2) == pytest.approx((900, 500))
    # crop pixel centres map to the right full-image positions and back
    uv = np.array([[0.0, 0.0], [191.0, 255.0], [95.5, 127.5]])
    full = cam.to_full(uv)
    np.testing.assert_allclose(full[2], [900, 500], atol=1e-9)
    np.testing.assert_allclose(full[0], [x0 + 0.5 * w / 192, y0 + 0.5 * h / 256], atol=1e-9)
    np.testing.assert_allclose(cam.to_crop(full), uv, atol=1e-9)
    pts = np.random.default_rng(0).normal(size=(30, 3)) * 100 + [0, 0, 2000]
    uv_full = project_camera_frame(pts, K, np.zeros(5))
    np.testing.assert_allclose(cam.project(pts), cam.to_crop(uv_full), atol=1e-9)
    dist = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
    np.testing.assert_allclose(
        cam.project(pts, dist), cam.to_crop(project_camera_frame(pts, K, dist)), atol=1e-9
    )


def test_infant_mesh_is_local_and_renders_a_body():
    from distill.render import rasterize

    rig = infant_rig()
    v, f = np.asarray(rig.template), np.asarray(rig.faces)
    edges = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=-1)
    assert edges.max() < 2 * 9.0  # no triangle spans between primitives
    assert f.max() < v.shape[0] - 308  # keypoint vertices are not part of the surface
    out = body.forward(rig, jnp.asarray(P.rest_params(rig, 1100.0), jnp.float32))
    K = jnp.array([[313.0, 0, 95.5], [0, 313.0, 127.5], [0, 0, 1]])
    r = rasterize(out.vertices, rig.faces, K, (256, 192), patch=8)
    m = np.asarray(r.mask)
    rows, cols = np.nonzero(m)
    # infant ≈ 45 cm crown to heel at 1.1 m with f = 313 px → ≈ 130 px tall, centred
    assert 110 < rows.max() - rows.min() < 170 and 4000 < m.sum() < 12000
    assert abs(cols.mean() - 95.5) < 3
