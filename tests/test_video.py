"""``mvbench.video``: H.264 (PyAV) and mp4v (OpenCV) writers, read back with OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.synthetic import render_board_images, ring_rig
from mvbench._atomic import file_mode
from mvbench.errors import InputError
from mvbench.video import VideoWriter, write_video

from helpers import read_frames


def _psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * np.log10(255.0**2 / mse)


def _scene(t, h=90, w=161):
    """A smooth moving pattern (BGR) with a hard-edged square: something a codec must keep."""
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack(
        [128 + 100 * np.sin((x + 3 * t) / 9.0), 128 + 100 * np.cos((y - 2 * t) / 7.0), np.full((h, w), 90.0)],
        -1,
    )
    img[20:50, 30 + t : 60 + t] = 250
    return img.clip(0, 255).astype(np.uint8)


@pytest.mark.parametrize("codec", ["h264", "mp4v"])
def test_colour_frames_round_trip_with_odd_sizes_padded(tmp_path, codec):
    frames = [_scene(t) for t in range(12)]
    path = tmp_path / f"v_{codec}.mp4"
    assert write_video(path, frames, 15.0, codec=codec, crf=18) == 12
    back = read_frames(path)
    assert len(back) == 12 and back[0].shape == (90, 162, 3)  # 161 wide → padded to 162
    assert min(_psnr(b[:, :161], f) for b, f in zip(back, frames)) > 30
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left
    assert path.stat().st_mode & 0o777 == file_mode()  # as every other file written, not mkstemp's 0600
    cap = cv2.VideoCapture(str(path))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(15.0, rel=1e-3)
    cap.release()


def test_h264_board_video_is_far_smaller_and_its_error_below_the_sensor_noise(tmp_path):
    rig = ring_rig(1, size=(640, 480), seed=3)
    spec = "charuco:7x5:60:45:DICT_6X6_250"
    noisy = [
        im for im, _ in render_board_images(rig, spec, n_frames=16, seed=1)["cam01"]
    ]  # σ = 2 grey levels
    clean = [im for im, _ in render_board_images(rig, spec, n_frames=16, seed=1, noise_sigma=0.0)["cam01"]]
    h264, mp4v = tmp_path / "h264.mp4", tmp_path / "mp4v.mp4"
    write_video(h264, noisy, 30.0, codec="h264", crf=20)
    write_video(mp4v, noisy, 30.0, codec="mp4v")  # OpenCV's default rate
    back = [cv2.cvtColor(b, cv2.COLOR_BGR2GRAY) for b in read_frames(h264)]
    assert len(back) == 16
    # the decoded board is as close to the noise-free one as the noisy input itself is (measured
    # 42.9 dB against 42.1), from well under half mp4v's bytes (measured 0.38)
    q_video = np.mean([_psnr(b, c) for b, c in zip(back, clean)])
    q_input = np.mean([_psnr(n, c) for n, c in zip(noisy, clean)])
    assert q_video > q_input and h264.stat().st_size < 0.5 * mp4v.stat().st_size


def test_bad_frames_and_failures_leave_nothing(tmp_path):
    path = tmp_path / "v.mp4"
    with pytest.raises(InputError, match="frame 1 is 98×64, the first was 96×64"):
        write_video(path, [np.zeros((64, 96, 3), np.uint8), np.zeros((64, 98, 3), np.uint8)], 10.0)
    with pytest.raises(InputError, match="no frames"):
        write_video(path, [], 10.0)
    with pytest.raises(InputError, match="expected uint8"):
        write_video(path, [np.zeros((64, 96), np.float32)], 10.0)
    with pytest.raises(InputError, match="unknown video codec"):
        VideoWriter(path, 10.0, codec="avi")
    with pytest.raises(RuntimeError, match="stop"):
        with VideoWriter(path, 10.0) as w:
            w.write(np.zeros((64, 96), np.uint8))
            raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("codec", ["h264", "mp4v"])
def test_pyav_and_opencv_read_the_same_pixels_and_frames(tmp_path, codec):
    from mvbench.video import read_video

    path = tmp_path / f"v_{codec}.mp4"
    write_video(path, [_scene(t) for t in range(12)], 15.0, codec=codec)
    everything = read_frames(path)
    for backend, threads in (("opencv", 0), ("opencv", 1), ("pyav", 0), ("pyav", 1)):
        got = list(read_video(path, backend=backend, threads=threads))
        assert [f for f, _ in got] == list(range(12))
        assert all(np.array_equal(a, b) for (_, a), b in zip(got, everything)), (backend, threads)
        some = list(read_video(path, np.array([9, 0, 4, 30]), backend=backend))  # sorted; past the end absent
        assert [f for f, _ in some] == [0, 4, 9] and np.array_equal(some[2][1], everything[9])
        assert list(read_video(path, np.array([], np.int64), backend=backend)) == []
    with pytest.raises(InputError, match="video not found or unreadable"):
        read_video(tmp_path / "none.mp4", backend="pyav")
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    for backend in ("opencv", "pyav"):
        with pytest.raises(InputError, match="video not found or unreadable"):
            list(read_video(tmp_path / "junk.mp4", backend=backend))
    with pytest.raises(InputError, match="unknown video backend"):
        read_video(path, backend="gstreamer")


def test_decode_ahead_keeps_order_raises_where_the_source_failed_and_stops_early():
    import threading

    from mvbench.video import decode_ahead

    assert list(decode_ahead(iter(range(50)), depth=3)) == list(range(50))
    produced, closed = [], threading.Event()

    def source():
        try:
            for i in range(1000):
                produced.append(i)
                if i == 7:
                    raise ValueError("frame 7 is damaged")
                yield i
        finally:
            closed.set()

    got = []
    with pytest.raises(ValueError, match="frame 7 is damaged"):
        for item in decode_ahead(source(), depth=2):
            got.append(item)
    assert got == list(range(7)) and closed.wait(5)

    def endless():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()

    closed.clear()
    stream = decode_ahead(endless(), depth=4)
    assert [next(stream) for _ in range(3)] == [0, 1, 2]
    stream.close()  # the caller stops early: the thread ends and closes its source
    assert closed.wait(5) and not any(t.name == "mvbench-decode-ahead" for t in threading.enumerate())
