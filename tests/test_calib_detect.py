"""Board detection on hard synthetic renders (issue 19): uneven light, blur, partial ChArUco
boards, the legacy pattern, implausible grids and a wrong grid size in the spec."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib import calibrate, parse_board
from calib.boards import edge_sharpness
from calib.checkerboard import implausible_grid
from calib.detect import detect_images
from calib.synthetic import render_board_images, ring_rig
from mvbench.errors import InputError

CHECKER = "checkerboard:6x5:80"  # cols + rows odd: the 180° turn is told apart by colour


@pytest.fixture(scope="module")
def checker_frames():
    rig = ring_rig(2, size=(960, 540), seed=2)
    return rig, render_board_images(rig, CHECKER, n_frames=16, seed=4, max_tilt_deg=40)


def _uneven(img, lo=0.3, hi=1.1, sigma=1.4):
    """A light falling off across the frame (x 0.3 → 1.1) and a defocus blur."""
    h, w = img.shape
    gain = np.linspace(lo, hi, w)[None, :] * np.linspace(0.8, 1.0, h)[:, None]
    out = cv2.GaussianBlur(img.astype(np.float32), (0, 0), sigma) * gain
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def test_checkerboard_cascade_under_uneven_light_and_blur(checker_frames):
    rig, frames = checker_frames
    board = parse_board(CHECKER)
    ims = {n: [_uneven(im) for im, _ in v] for n, v in frames.items()}
    det = detect_images(board, ims, workers=1)
    truth = np.stack([[gt for _, gt in frames[n]] for n in rig.names])
    full = np.isfinite(truth[..., 0]).all(-1)
    # boards seen at a grazing angle (squares under ~20 px tall) are lost by any detector
    visible = full & (np.nan_to_num(np.ptp(truth, axis=2)).min(-1) > 100)
    found = det.seen & full
    assert (det.seen & visible).sum() >= 0.8 * visible.sum() and visible.sum() >= 10
    err = det.corners[found] - truth[found]
    assert np.sqrt(np.mean(np.sum(err**2, -1))) < 0.5  # and in the right order (no 180° swap)
    assert set(det.method[det.seen]) <= {"sb", "classic"} and det.seen.any()
    assert not any("blurred" in r for _, _, r in det.rejected)  # 16 frames: a photo set, nothing dropped
    # sharpness tracks the blur, whatever the light
    g = frames[rig.names[0]][int(np.where(found[0])[0][0])]
    sharp = edge_sharpness(g[0], g[1])
    blurred = edge_sharpness(_uneven(g[0], sigma=3.0), g[1])
    assert blurred < 0.6 * sharp


def test_implausible_grids_are_rejected_with_a_reason():
    gx, gy = np.meshgrid(np.arange(6) * 30.0 + 100, np.arange(5) * 28.0 + 50)
    grid = np.stack([gx, gy], -1)
    assert implausible_grid(grid) == ""
    folded = grid.copy()
    folded[2, 2], folded[2, 3] = grid[2, 3].copy(), grid[2, 2].copy()
    assert "folded" in implausible_grid(folded)
    uneven = grid.copy()
    uneven[:, 4:] += [70.0, 0.0]
    assert "uneven spacing" in implausible_grid(uneven)


def test_wrong_grid_size_says_what_the_footage_shows(checker_frames, tmp_path):
    rig, frames = checker_frames
    name = rig.names[1]
    for f in (3, 4, 5, 6):  # the board fully in view
        cv2.imwrite(
            str(tmp_path / f"{f:03d}.png"),
            cv2.resize(frames[name][f][0], (640, 360), interpolation=cv2.INTER_AREA),
        )
    # squares counted instead of inner corners: 7x6 given for a 6x5 board
    with pytest.raises(
        InputError, match=r"no board found in 4 frames.*the footage shows a checkerboard:6x5:80 board"
    ):
        calibrate("checkerboard:7x6:80", {name: str(tmp_path)}, intrinsics_only=True)


@pytest.fixture(scope="module")
def charuco_frames():
    rig = ring_rig(2, size=(960, 540), seed=5)
    frames = render_board_images(
        rig, "charuco:7x6:90:68:DICT_5X5_100:legacy", n_frames=24, seed=6, extent_mm=(900.0, 600.0)
    )
    return rig, frames


def test_charuco_legacy_pattern_chosen_from_the_footage_and_partial_boards_used(charuco_frames):
    rig, frames = charuco_frames
    ims = {n: [im for im, _ in v] for n, v in frames.items()}
    auto = parse_board("charuco:7x6:90:68:DICT_5X5_100")
    assert auto.pattern == "undecided"
    det = detect_images(auto, ims, workers=1)
    assert auto.pattern == "legacy" and auto.pattern_votes["legacy"] > auto.pattern_votes["new"]
    truth = np.stack([[gt for _, gt in frames[n]] for n in rig.names])
    ok = np.isfinite(det.corners[..., 0]) & np.isfinite(truth[..., 0])
    assert np.sqrt(np.mean(np.sum((det.corners[ok] - truth[ok]) ** 2, -1))) < 0.4
    n_corners = np.isfinite(det.corners[..., 0]).sum(-1)
    partial = det.seen & (n_corners < auto.n_corners)
    assert partial.sum() >= 2  # boards half out of the frame still give views
    forced = detect_images(parse_board("charuco:7x6:90:68:DICT_5X5_100:new"), ims, workers=1)
    assert forced.seen.sum() < 0.5 * det.seen.sum()


def test_blurred_video_frames_are_skipped_by_sharpness(charuco_frames):
    rig, frames = charuco_frames
    name = rig.names[0]
    ims = [im for im, _ in frames[name]] * 2  # 48 frames: enough to judge a camera's sharpness
    blurred = list(range(1, 48, 8))
    ims = [cv2.GaussianBlur(im, (0, 0), 2.5) if k in blurred else im for k, im in enumerate(ims)]
    board = parse_board("charuco:7x6:90:68:DICT_5X5_100:legacy")
    det = detect_images(board, {name: ims}, workers=1)
    dropped = {f for c, f, r in det.rejected if r.startswith("blurred")}
    assert dropped and dropped <= set(blurred)  # no sharp frame dropped
    assert not det.seen[0, blurred].any()  # every blurred frame is either dropped or not decoded at all
    assert det.seen[0].sum() >= 20
