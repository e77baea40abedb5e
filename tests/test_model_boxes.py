"""Person boxes for top-down models: keypoint extents, CSV files, a YOLO-style ONNX detector."""

import numpy as np
import pytest

from mvbench.errors import InputError
from mvbench.models.boxes import CsvBoxes, keypoint_extent, resolve_boxes


def test_keypoint_extent_uses_confident_points_and_grows_by_margin():
    kp = np.array([[[10, 20, 0.9], [50, 100, 0.8], [500, 500, 0.1]],   # the low-confidence one is ignored
                   [[10, 20, 0.9], [np.nan, np.nan, 0.0], [0, 0, 0.2]]], np.float32)
    box = keypoint_extent(kp, margin=0.1)
    assert np.allclose(box[0], [10 - 4, 20 - 8, 50 + 4, 100 + 8])
    assert np.isnan(box[1]).all()  # fewer than 2 confident points


class _Rec:
    id = "infant01/s1/rec01"


def test_csv_boxes_pick_the_best_scoring_box_per_frame(tmp_path):
    p = tmp_path / "boxes.csv"
    p.write_text("recording,camera,frame,x0,y0,x1,y1,score\n"
                 "infant01/s1/rec01,cam01,0,0,0,10,10,0.5\n"
                 "infant01/s1/rec01,cam01,0,5,5,50,50,0.9\n"
                 "infant01/s1/rec01,cam01,20,1,2,3,4,0.7\n"
                 "infant01/s1/rec01,cam02,0,7,7,9,9,0.7\n")
    fn = CsvBoxes(p).for_camera(_Rec(), "cam01")
    out = fn(np.array([0, 10, 20]))
    assert np.allclose(out[0], [5, 5, 50, 50, 0.9]) and np.isnan(out[1]).all() and np.allclose(out[2], [1, 2, 3, 4, 0.7])
    assert np.isnan(CsvBoxes(p).for_camera(_Rec(), "cam09")(np.array([0]))).all()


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


def test_yolo_detector_letterbox_nms_and_one_subject(tmp_path):
    from mvbench.models import testmodels as tm
    from mvbench.models.detector import DetectorBoxes, nms

    # letterbox of a 640x360 frame into 640x640: scale 1, 140 px of padding at the top
    cand = np.array([[300, 300, 100, 200, 0.9, 0.1],   # the person
                     [305, 305, 100, 200, 0.8, 0.0],   # a duplicate of it (suppressed)
                     [500, 400, 60, 60, 0.5, 0.9],     # a second, weaker person
                     [100, 200, 50, 50, 0.1, 0.9]]     # below the score threshold
                    + [[0, 0, 1, 1, 0, 0]] * 6)       # empty anchors (a real head has thousands)
    det = DetectorBoxes(tm.constant_detector(tmp_path / "det.onnx", cand))
    boxes, scores = det.detect(np.zeros((360, 640, 3), np.uint8))
    assert np.allclose(scores, [0.9, 0.5])
    assert np.allclose(boxes[0], [250, 200 - 140, 350, 400 - 140])
    fn = det.for_camera(None, "cam01")
    assert np.allclose(fn(np.array([0]), np.zeros((1, 360, 640, 3), np.uint8))[0], [*boxes[0], 0.9])
    # a 1280x720 frame is halved: image px = (input px − pad) / 0.5
    boxes, _ = det.detect(np.zeros((720, 1280, 3), np.uint8))
    assert np.allclose(boxes[0], [500, 120, 700, 520])
    keep = nms(np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30.0]]), np.array([0.5, 0.9, 0.4]))
    assert keep.tolist() == [1, 2]
