"""Person boxes for top-down models: keypoint extents, CSV files, a YOLO-style ONNX detector."""

import os

import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.models.boxes import CsvBoxes, keypoint_extent, resolve_boxes


def test_keypoint_extent_uses_confident_points_and_grows_by_margin():
    kp = np.array(
        [
            [[10, 20, 0.9], [50, 100, 0.8], [500, 500, 0.1]],  # the low-confidence one is ignored
            [[10, 20, 0.9], [np.nan, np.nan, 0.0], [0, 0, 0.2]],
        ],
        np.float32,
    )
    box = keypoint_extent(kp, margin=0.1)
    assert np.allclose(box[0], [10 - 4, 20 - 8, 50 + 4, 100 + 8])
    assert np.isnan(box[1]).all()  # fewer than 2 confident points


class _Rec:
    id = "infant01/s1/rec01"


def test_csv_boxes_keep_every_box_best_score_first(tmp_path):
    p = tmp_path / "boxes.csv"
    p.write_text(
        "recording,camera,frame,x0,y0,x1,y1,score\n"
        "infant01/s1/rec01,cam01,0,0,0,10,10,0.5\n"
        "infant01/s1/rec01,cam01,0,5,5,50,50,0.9\n"
        "infant01/s1/rec01,cam01,20,1,2,3,4,0.7\n"
        "infant01/s1/rec01,cam02,0,7,7,9,9,0.7\n"
    )
    boxes = CsvBoxes(p)
    assert boxes.multi
    out = boxes.for_camera(_Rec(), "cam01")(np.array([0, 10, 20]))
    assert out.shape == (3, 2, 5)  # every box a person slot: nothing chosen by score or size
    assert np.allclose(out[0], [[5, 5, 50, 50, 0.9], [0, 0, 10, 10, 0.5]])
    assert np.isnan(out[1]).all() and np.allclose(out[2, 0], [1, 2, 3, 4, 0.7]) and np.isnan(out[2, 1]).all()
    assert boxes.for_camera(_Rec(), "cam02")(np.array([0])).shape == (1, 1, 5)
    assert np.isnan(boxes.for_camera(_Rec(), "cam09")(np.array([0]))).all()


def test_csv_with_one_box_per_frame_stays_single_person_and_fingerprints_its_rows(tmp_path):
    p = tmp_path / "boxes.csv"
    rows = [
        "recording,camera,frame,x0,y0,x1,y1",
        "infant01/s1/rec01,cam01,0,0,0,10,10",
        "infant01/s1/rec01,cam01,3,1,1,20,20",
        "infant01/s1/rec01,cam02,0,7,7,9,9",
    ]
    p.write_text("\n".join(rows) + "\n")
    boxes = CsvBoxes(p)
    out = boxes.for_camera(_Rec(), "cam01")(np.array([0, 1, 3]))
    assert (
        not boxes.multi and out.shape == (3, 4) and np.allclose(out[[0, 2]], [[0, 0, 10, 10], [1, 1, 20, 20]])
    )
    a1, a2 = boxes.fingerprint(_Rec(), "cam01"), boxes.fingerprint(_Rec(), "cam02")
    # another camera's row changes: this camera's boxes, and so its fingerprint, do not
    p.write_text("\n".join(rows[:-1] + ["infant01/s1/rec01,cam02,0,7,7,9,10"]) + "\n")
    assert CsvBoxes(p).fingerprint(_Rec(), "cam01") == a1 and CsvBoxes(p).fingerprint(_Rec(), "cam02") != a2


def test_a_frame_with_too_many_boxes_is_one_line(tmp_path):
    p = tmp_path / "boxes.csv"
    p.write_text(
        "recording,camera,frame,x0,y0,x1,y1\n"
        + "".join(f"r/s/x,cam01,7,{i},0,{i + 5},5\n" for i in range(33))
    )
    with pytest.raises(InputError, match=r"r/s/x cam01 frame 7 has more than 32 boxes"):
        CsvBoxes(p)


def test_bad_csv_is_one_clear_error(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("recording,camera,frame,x0,y0\n")
    with pytest.raises(InputError, match="lacks column"):
        resolve_boxes(str(p))
    p.write_text("recording,camera,frame,x0,y0,x1,y1\nr,c,0,10,10,5,20\n")
    with pytest.raises(InputError, match="x1 > x0"):
        CsvBoxes(p)
    with pytest.raises(InputError, match="not found"):
        resolve_boxes(str(tmp_path / "none.csv"))


def test_yolo_detector_letterbox_nms_and_every_person(tmp_path):
    import models_util as tm
    from mvbench.models.detector import DetectorBoxes, nms

    # letterbox of a 640x360 frame into 640x640: scale 1, 140 px of padding at the top
    cand = np.array(
        [
            [300, 300, 100, 200, 0.9, 0.1],  # the person
            [305, 305, 100, 200, 0.8, 0.0],  # a duplicate of it (suppressed)
            [500, 400, 60, 60, 0.5, 0.9],  # a second, weaker person
            [100, 200, 50, 50, 0.1, 0.9],
        ]  # below the score threshold
        + [[0, 0, 1, 1, 0, 0]] * 6
    )  # empty anchors (a real head has thousands)
    det = DetectorBoxes(tm.constant_detector(tmp_path / "det.onnx", cand))
    boxes, scores = det.detect(np.zeros((360, 640, 3), np.uint8))
    assert np.allclose(scores, [0.9, 0.5])
    assert np.allclose(boxes[0], [250, 200 - 140, 350, 400 - 140])
    fn = det.for_camera(None, "cam01")
    both = fn(np.array([0, 1]), np.zeros((2, 360, 640, 3), np.uint8))
    assert both.shape == (2, 2, 5)  # both people kept, best first: which is the infant is not decided here
    assert np.allclose(both[1], [[*boxes[0], 0.9], [*boxes[1], 0.5]])
    assert DetectorBoxes(det.path, max_people=1).for_camera(None, "cam01")(
        np.array([0]), np.zeros((1, 360, 640, 3), np.uint8)
    ).shape == (1, 1, 5)
    # a 1280x720 frame is halved: image px = (input px − pad) / 0.5
    boxes, _ = det.detect(np.zeros((720, 1280, 3), np.uint8))
    assert np.allclose(boxes[0], [500, 120, 700, 520])
    keep = nms(np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30.0]]), np.array([0.5, 0.9, 0.4]))
    assert keep.tolist() == [1, 2]


def test_keypoint_boxes_of_a_several_people_file_and_content_fingerprints(small_cohort, tmp_path):
    import shutil

    from mvbench.cohort import load_cohort
    from mvbench.keypoints import KeypointSet, read_keypoints, write_keypoints
    from mvbench.models.boxes import KeypointBoxes

    shutil.copytree(small_cohort.path, tmp_path / "c")
    rec = load_cohort(tmp_path / "c").recordings[0]
    one = read_keypoints(rec.keypoint_path("sapiens", "cam01"))
    two = np.stack([one.keypoints, one.keypoints + np.array([300, 40, 0], np.float32)], axis=1)
    write_keypoints(rec.keypoint_path("pair", "cam01"), KeypointSet(two, one.frame_index, one.layout))
    box = KeypointBoxes("pair").for_camera(rec, "cam01")(one.frame_index[:3])
    assert box.shape == (3, 2, 4)
    assert np.allclose(box[:, 0], keypoint_extent(one.keypoints[:3]))
    assert np.allclose(box[:, 1], keypoint_extent(one.keypoints[:3]) + [300, 40, 300, 40])
    # the fingerprint follows the bytes: the same content rewritten keeps it, a change with the
    # size and mtime put back does not
    src = KeypointBoxes("sapiens")
    path = rec.keypoint_path("sapiens", "cam01")
    fp = src.fingerprint(rec, "cam01")
    data, st = path.read_bytes(), path.stat()
    path.write_bytes(data)
    assert src.fingerprint(rec, "cam01") == fp
    changed = bytearray(data)
    changed[-40] ^= 0xFF
    path.write_bytes(bytes(changed))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert src.fingerprint(rec, "cam01") != fp and src.fingerprint(rec, "cam02") == src.fingerprint(
        rec, "cam02"
    )


def test_triangulated_boxes_reproject_the_reference_with_the_full_lens(small_cohort, tmp_path):
    """The box is the extent of cv2.projectPoints of the reference's joints in the image, grown by
    10 %; between reference frames the nearest within 5 frames, else NaN; a joint behind the camera
    or outside the image drops out."""
    import shutil

    import cv2

    from mvbench.cohort import load_cohort
    from mvbench.models.boxes import TriangulatedBoxes
    from mvbench.synth import load_ground_truth
    from mvbench.triangulation import Triangulation, write_triangulation

    shutil.copytree(small_cohort.path, tmp_path / "c")
    rec = load_cohort(tmp_path / "c").recordings[0]
    world = load_ground_truth(rec.ground_truth_path)["keypoints_3d"][::10][:5]  # frames 0, 10, …, 40
    T, J = world.shape[:2]
    world[1, 5:] = np.nan  # frame 10: only 5 joints
    world[2, 2:] = np.nan  # frame 20: only 2
    world[3, 1:] = np.nan  # frame 30: 1 joint → no box
    tri = Triangulation(world, np.ones((2, T, J)), np.ones((T, J)), np.full((T, J), 2), 0)
    write_triangulation(
        rec.path / "triangulated" / "gt.npz",
        tri,
        np.arange(0, 50, 10),
        "goliath308",
        ["cam01", "cam02"],
        method="robust",
        sigma_mm=150.0,
        conf_gate=0.5,
        refine=False,
    )
    cam = rec.session.rig()["cam02"]
    fn = TriangulatedBoxes("gt").for_camera(rec, "cam02")
    got = fn(np.array([0, 3, 5, 6, 10, 20, 30, 46, 41]))
    for row, t in ((0, 0), (1, 0), (2, 0), (3, 1), (4, 1), (5, 2)):  # 3 → 0; 5: a tie → the earlier; 6 → 10
        pts = world[t][np.isfinite(world[t]).all(-1)]
        uv = cv2.projectPoints(pts, cam.rvec, cam.t, cam.K, cam.dist)[0][:, 0]
        W, H = cam.size
        uv = uv[(uv[:, 0] >= -0.5) & (uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)]
        lo, hi = uv.min(0), uv.max(0)
        grow = 0.1 * np.maximum(hi - lo, 1.0)
        assert np.allclose(got[row], [*(lo - grow), *(hi + grow)], atol=1e-6), row
    assert (
        np.isnan(got[6]).all() and np.isnan(got[7]).all() and np.isfinite(got[8]).all()
    )  # 30: 1 joint; 46, 41: 6, 1 from 40
    # a joint behind the camera never widens the box, wherever its projection lands
    behind = world[0].copy()
    centre, axis = cam.center, cam.R[2]
    behind[0] = centre - 500 * axis + 200 * cam.R[0] + 150 * cam.R[1]  # mirrored into the picture
    from mvbench.models.boxes import reprojected_boxes

    assert np.allclose(reprojected_boxes(behind[None], cam), reprojected_boxes(world[0][None, 1:], cam))
