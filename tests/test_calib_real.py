"""Calibration on real photographs (issue 19): Pose2Sim's demo intrinsics photos.

``pose2sim`` (PyPI; tested with 0.4.15 — a 16 MB wheel, ``pip install --no-deps pose2sim==0.4.15``,
its dependencies are not needed here — and 0.10.49, 51 MB) ships, in ``Demo/calibration`` (0.4.x)
or ``Demo_SinglePerson/calibration`` (0.10.x), the same 7 phone-camera photos per camera of a printed 4x7 (inner corners), 60 mm checkerboard for 4
portrait 1088x1920 cameras (oblique views, some blur, uneven light) and ``Calib.qca.txt``, a
Qualisys motion-capture calibration of the same cameras (focal lengths in 1/64 px). The tests
skip when the package is absent.
"""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib import FrameSource, calibrate, detect_all, parse_board

SPEC = "checkerboard:4x7:60"


def _demo() -> tuple[Path, dict[str, str]]:
    """The demo calibration folder and camera name → photo folder (located, not imported)."""
    try:
        dist = importlib.metadata.distribution("pose2sim")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("pose2sim is not installed (pip install --no-deps pose2sim==0.4.15)")
    for demo, folder in (("Demo", "int_cam{}_img"), ("Demo_SinglePerson", "int_cam{:02d}_img")):
        root = Path(dist.locate_file("Pose2Sim")) / demo / "calibration"
        sources = {f"cam{i:02d}": str(root / "intrinsics" / folder.format(i)) for i in range(1, 5)}
        if (root / "Calib.qca.txt").exists() and all(Path(p).is_dir() for p in sources.values()):
            return root, sources
    pytest.skip(f"pose2sim {dist.version} does not ship the demo calibration photos")


def _qualisys_focal(root: Path) -> np.ndarray:
    """fx of each camera (px) from the Qualisys file: its intrinsics are in 1/64 px units."""
    text = (root / "Calib.qca.txt").read_text()
    return np.array([float(v) / 64.0 for v in re.findall(r'focalLengthU="([\d.]+)"', text)])


@pytest.fixture(scope="module")
def photos():
    root, sources = _demo()
    board = parse_board(SPEC)
    det = detect_all(board, {n: FrameSource(p) for n, p in sources.items()}, workers=2)
    return root, sources, board, det


@pytest.mark.slow
def test_every_camera_calibrated_within_1pct_of_motion_capture(photos):
    root, sources, board, det = photos
    assert det.sizes == [(1088, 1920)] * 4  # portrait cameras
    # the cascade finds the board in 6-7 of 7 photos of every camera (the sector-based detector
    # alone finds it in 2-5: the "found in only 2 frame(s)")
    assert det.seen.sum(1).min() >= 6
    assert all("classic-scaled" in det.method_counts(c) for c in range(4))
    rig, rep = calibrate(board, sources, detections=det, intrinsics_only=True)
    assert rep.distortion == "k1k2"  # 7 photos are too few for a k3 term
    truth = _qualisys_focal(root)
    focal = np.array([c.K[0, 0] for c in rig])
    assert np.abs(focal / truth - 1).max() < 0.01
    assert max(c.rms_px for c in rep.cameras) < 0.5
    # the same numbers as plain cv2.calibrateCamera on the same detections and model
    for c, cam in enumerate(rig):
        views = [f for f in range(det.corners.shape[1]) if det.seen[c, f]]
        kept = [f for f in views if int(det.frames[f]) in rep.cameras[c].view_rms_px]
        objs = [board.object_points.astype(np.float32)] * len(kept)
        imgs = [det.corners[c, f].astype(np.float32).reshape(-1, 1, 2) for f in kept]
        _, K, *_ = cv2.calibrateCamera(objs, imgs, det.sizes[c], None, None, flags=cv2.CALIB_FIX_K3)
        assert abs(cam.K[0, 0] / K[0, 0] - 1) < 1e-4


@pytest.mark.slow
def test_real_photo_turned_to_landscape_and_upside_down_keeps_corner_order(photos):
    """A camera mounted sideways or upside down sees the same board: the corner with a given id
    must land on the same physical corner (the 180° ambiguity resolved by the square colours)."""
    root, sources, board, det = photos
    c = 0
    f = int(np.where(det.seen[c])[0][0])
    gray = cv2.imread(str(FrameSource(sources["cam01"]).files[int(det.frames[f])]), cv2.IMREAD_GRAYSCALE)
    h, w = gray.shape
    ref = det.corners[c, f]
    turned = board.detect_frame(cv2.rotate(gray, cv2.ROTATE_180))
    np.testing.assert_allclose(turned.corners, np.stack([w - 1 - ref[:, 0], h - 1 - ref[:, 1]], 1), atol=0.3)
    side = board.detect_frame(cv2.rotate(gray, cv2.ROTATE_90_CLOCKWISE))  # landscape, 1920x1088
    np.testing.assert_allclose(side.corners, np.stack([h - 1 - ref[:, 1], ref[:, 0]], 1), atol=0.3)
