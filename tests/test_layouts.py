"""Keypoint layouts: the Goliath-308 / MHR-70 indices (docs/metrics.md, "Joint sets"), named sets, flip permutation, mapping between layouts."""

import numpy as np
import pytest

from mvbench.layouts import LAYOUTS, convert, get_layout, joint_set, mapping


def test_sizes_and_mhr70_is_goliaths_first_70():
    g, m, c = LAYOUTS["goliath308"], LAYOUTS["mhr70"], LAYOUTS["coco17"]
    assert (len(g), len(m), len(c)) == (308, 70, 17)
    assert g.keypoints[:70] == m.keypoints
    assert len(set(g.keypoints)) == 308


def test_design_indices():
    g = LAYOUTS["goliath308"]
    named = {
        0: "nose",
        1: "left_eye",
        2: "right_eye",
        5: "left_shoulder",
        9: "left_hip",
        14: "right_ankle",
        15: "left_big_toe",
        20: "right_heel",
        41: "right_wrist",
        62: "left_wrist",
        63: "left_olecranon",
        68: "right_acromion",
        69: "neck",
    }
    for i, n in named.items():
        assert g.keypoints[i] == n
    assert all(g.keypoints[i].startswith("right_") for i in range(21, 41))
    assert all(g.keypoints[i].startswith("left_") for i in range(42, 62))
    assert g.keypoints[21] == "right_thumb4" and g.keypoints[24] == "right_thumb_third_joint"
    regions = {
        70: "midline",
        78: "right_eyebrow",
        87: "left_eyebrow",
        96: "left_upper_eye",
        178: "nose",
        188: "lips",
        220: "left_ear",
        246: "right_ear",
        272: "left_iris",
        299: "right_pupil",
    }
    for i, r in regions.items():
        assert g.keypoints[i] == f"face_{r}_0"
    assert g.keypoints[307] == "face_right_pupil_8"


def test_named_sets():
    assert joint_set("core11", "goliath308").tolist() == [69, 5, 6, 7, 8, 62, 41, 11, 12, 13, 14]
    assert joint_set("core13", "goliath308").tolist() == [69, 5, 6, 7, 8, 62, 41, 11, 12, 13, 14, 9, 10]
    assert joint_set("core11", "mhr70").tolist() == joint_set("core11", "goliath308").tolist()
    assert joint_set("mhr70", "goliath308").tolist() == list(range(70))
    assert joint_set("face238", "goliath308").tolist() == list(range(70, 308))
    assert joint_set("head5", "goliath308").tolist() == [0, 1, 2, 3, 4]
    assert sorted(joint_set("major12", "goliath308").tolist()) == [5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 41, 62]
    assert joint_set("face238", "mhr70").size == 0
    # coco17 lacks the neck: core11 resolves to the 10 joints it has, or fails when strict
    assert joint_set("core11", "coco17").tolist() == [5, 6, 7, 8, 9, 10, 13, 14, 15, 16]
    with pytest.raises(KeyError):
        joint_set("core11", "coco17", strict=True)
    with pytest.raises(KeyError):
        joint_set("no_such_set")
    with pytest.raises(KeyError):
        get_layout("no_such_layout")
    assert joint_set("all", "goliath308").size == 308


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_flip_is_an_involution_that_swaps_sides(name):
    lay = LAYOUTS[name]
    perm = lay.flip_permutation
    assert sorted(perm.tolist()) == list(range(len(lay)))
    np.testing.assert_array_equal(perm[perm], np.arange(len(lay)))
    for i, j in enumerate(perm):
        a, b = lay.keypoints[i], lay.keypoints[j]
        if "left" in a:
            assert b == a.replace("left", "right")
        elif "right" in a:
            assert b == a.replace("right", "left")
        else:
            assert i == j


def test_flip_maps_the_wrists():
    perm = LAYOUTS["goliath308"].flip_permutation
    assert perm[62] == 41 and perm[41] == 62
    assert perm[0] == 0 and perm[69] == 69 and perm[5] == 6
    assert perm[272] == 281  # left iris centre ↔ right iris centre


def test_coco17_to_goliath_mapping():
    s, d = mapping("coco17", "goliath308")
    pairs = dict(zip(s.tolist(), d.tolist()))
    assert len(pairs) == 17
    assert pairs[9] == 62 and pairs[10] == 41  # COCO left/right wrist
    assert pairs[11] == 9 and pairs[16] == 14 and pairs[0] == 0
    rng = np.random.default_rng(0)
    coco = rng.normal(size=(4, 17, 3))
    g = convert(coco, "coco17", "goliath308")
    assert g.shape == (4, 308, 3)
    np.testing.assert_array_equal(g[:, 62], coco[:, 9])
    assert np.isnan(g[:, 69]).all() and np.isnan(g[:, 70:]).all()  # absent → NaN, never 0
    back = convert(g, "goliath308", "coco17")
    np.testing.assert_array_equal(back, coco)
