"""The procedural infant skeleton: forward kinematics, skeletal scale, keypoints."""

import numpy as np

from mvbench.rotations import rotvec_to_matrix
from mvbench.layouts import LAYOUTS
from mvbench.skeleton import (
    INFANT_OFFSETS,
    JOINT_INDEX,
    JOINT_SCALE_GROUP,
    N_JOINTS,
    PARENTS,
    SCALE_GROUPS,
    BodyPose,
    bone_offsets,
    forward_kinematics,
    keypoint_definition,
    keypoints_world,
)


def _cumulative_offsets():
    out = np.zeros((N_JOINTS, 3))
    for j in range(N_JOINTS):
        k = j
        while k >= 0:
            out[j] += INFANT_OFFSETS[k]
            k = PARENTS[k]
    return out


def _pose(rng, T=4, scale=None):
    rv = rng.normal(0, 0.4, (T, N_JOINTS, 3))
    return BodyPose(
        root_R=rotvec_to_matrix(rng.normal(0, 1, (T, 3))),
        root_t=rng.normal(0, 100, (T, 3)),
        joint_rotvec=rv,
        log_scale=np.zeros(len(SCALE_GROUPS)) if scale is None else scale,
        expression=np.zeros((T, 6)),
    )


def test_tree_is_topologically_ordered():
    assert PARENTS[0] == -1 and np.all(PARENTS[1:] < np.arange(1, N_JOINTS))


def test_zero_pose_reproduces_cumulative_rest_offsets():
    I = np.broadcast_to(np.eye(3), (N_JOINTS, 3, 3))
    pos, rot = forward_kinematics(I, np.eye(3), np.zeros(3), INFANT_OFFSETS)
    np.testing.assert_allclose(pos, _cumulative_offsets(), atol=1e-12)
    np.testing.assert_allclose(rot, np.broadcast_to(np.eye(3), rot.shape), atol=1e-15)
    # a root transform moves the whole rest skeleton rigidly
    R, t = rotvec_to_matrix(np.array([0.3, -0.2, 1.0])), np.array([10.0, -20.0, 70.0])
    pos2, _ = forward_kinematics(I, R, t, INFANT_OFFSETS)
    np.testing.assert_allclose(pos2, _cumulative_offsets() @ R.T + t, atol=1e-12)


def test_scale_lengthens_bones_without_changing_directions():
    rng = np.random.default_rng(0)
    scale = rng.normal(0, 0.3, len(SCALE_GROUPS))
    base = _pose(rng)
    scaled = BodyPose(base.root_R, base.root_t, base.joint_rotvec, scale, base.expression)
    (p0, r0), (p1, r1) = base.joints(), scaled.joints()
    np.testing.assert_allclose(r0, r1, atol=1e-12)  # rotations unchanged
    b0 = p0[:, 1:] - p0[:, PARENTS[1:]]
    b1 = p1[:, 1:] - p1[:, PARENTS[1:]]
    ratio = np.exp(scale)[JOINT_SCALE_GROUP[1:]]
    np.testing.assert_allclose(b1, b0 * ratio[:, None], atol=1e-9)
    np.testing.assert_allclose(
        bone_offsets(scale), INFANT_OFFSETS * np.exp(scale)[JOINT_SCALE_GROUP][:, None]
    )


def test_joint_rotations_stay_orthonormal():
    _, rot = _pose(np.random.default_rng(1)).joints()
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


def test_keypoints_ride_on_their_joints():
    rng = np.random.default_rng(2)
    pose = _pose(rng, scale=rng.normal(0, 0.2, len(SCALE_GROUPS)))
    pos, rot = pose.joints()
    kp = pose.keypoints()
    assert kp.shape == (4, 308, 3)
    g = LAYOUTS["goliath308"]
    for name in ("left_wrist", "right_knee", "neck", "left_elbow"):
        np.testing.assert_allclose(kp[:, g.index[name]], pos[:, JOINT_INDEX[name]], atol=1e-9)
    joint, offset, group = keypoint_definition()
    i = g.index["nose"]
    expect = (
        np.einsum("tij,j->ti", rot[:, joint[i]], offset[i] * np.exp(pose.log_scale[group[i]]))
        + pos[:, joint[i]]
    )
    np.testing.assert_allclose(kp[:, i], expect, atol=1e-9)
    # expression moves only face points, and moves them
    expr = np.zeros((4, 6))
    expr[:, 0] = 1.0
    kp_e = keypoints_world(pos, rot, pose.log_scale, expr)
    np.testing.assert_array_equal(kp_e[:, :70], kp[:, :70])
    assert np.abs(kp_e[:, 70:] - kp[:, 70:]).max() > 3.0


def test_rest_body_is_left_right_symmetric():
    I = np.broadcast_to(np.eye(3), (N_JOINTS, 3, 3))
    pos, rot = forward_kinematics(I, np.eye(3), np.zeros(3), INFANT_OFFSETS)
    kp = keypoints_world(pos, rot)[:70]
    flip = LAYOUTS["mhr70"].flip_permutation
    np.testing.assert_allclose(kp[flip] * np.array([-1.0, 1.0, 1.0]), kp, atol=1e-9)
    # infant proportions: the head is big relative to the leg
    head_h = kp[LAYOUTS["mhr70"].index["nose"], 1] - kp[LAYOUTS["mhr70"].index["neck"], 1]
    leg = np.linalg.norm(kp[LAYOUTS["mhr70"].index["left_hip"]] - kp[LAYOUTS["mhr70"].index["left_ankle"]])
    assert leg < 4 * head_h
