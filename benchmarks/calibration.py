"""Calibration benchmark (issue 4): board detection throughput and end-to-end calibration.

Renders synthetic ChArUco videos through a known 8-camera rig, then times

* ``calib.detect_all`` (thread pool over (camera, frame-chunk) tasks), and
* plain per-frame sequential OpenCV (``VideoCapture.read`` → ``cvtColor`` →
  ``CharucoDetector.detectBoard`` in one loop, OpenCV's own threading left at its default),

and the full ``calib.calibrate`` on the detections, with its errors against the truth; the
calibration time is detection + calibration (the target: 8 cameras x 300 frames of 1080p in <= 90 s
on 2 cores). ``--inverted`` prints the board inverted and ``--behind N`` puts N cameras under the mat,
seeing the board from behind (the plain loop then finds little: it is no longer a like-for-like
comparison). The load average is printed: on a shared box, compare within one run.

    python benchmarks/calibration.py --cameras 8 --frames 300 --size 1920x1080
"""

from __future__ import annotations

import argparse
import collections
import os
import tempfile
import time

import cv2

from calib import FrameSource, calibrate, compare_rigs, detect_all, parse_board
from calib.synthetic import BoardRendering, render_board_videos, ring_rig

SPEC = "charuco:9x6:70:52:DICT_6X6_250"


def plain_opencv(board, paths) -> int:
    """The baseline: every frame of every video, one after another."""
    det = cv2.aruco.CharucoDetector(board._make_board())
    n = 0
    for p in paths.values():
        cap = cv2.VideoCapture(str(p))
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            det.detectBoard(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
            n += 1
        cap.release()
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--distortion", default="auto", help="auto | k1 | k1k2 | k3 | rational")
    ap.add_argument("--inverted", action="store_true", help="the board printed inverted")
    ap.add_argument(
        "--behind", type=int, default=0, help="cameras under the mat, seeing the board from behind"
    )
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    rig = ring_rig(args.cameras, size=(w, h), seed=3, below=tuple(range(args.behind)))
    load0 = os.getloadavg()
    board = parse_board(SPEC)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        rendering = BoardRendering(n_frames=args.frames, inverted=args.inverted)
        paths = render_board_videos(rig, SPEC, tmp, rendering, seed=5)
        t_render = time.perf_counter() - t
        total = args.cameras * args.frames

        t, c = time.perf_counter(), time.process_time()
        n_plain = plain_opencv(board, paths)
        t_plain, c_plain = time.perf_counter() - t, time.process_time() - c

        t, c = time.perf_counter(), time.process_time()
        det = detect_all(board, {n: FrameSource(p) for n, p in paths.items()}, workers=args.workers)
        t_ours, c_ours = time.perf_counter() - t, time.process_time() - c

        t, c = time.perf_counter(), time.process_time()
        est, rep = calibrate(
            board, {n: str(p) for n, p in paths.items()}, detections=det, distortion=args.distortion
        )
        t_cal, c_cal = time.perf_counter() - t, time.process_time() - c
    err = compare_rigs(est, rig)
    load1 = os.getloadavg()
    print(
        f"cores: {os.cpu_count()}, {args.cameras} cameras x {args.frames} frames at {w}x{h} ({total} frames)"
        + (", board inverted" if args.inverted else "")
        + (f", {args.behind} camera(s) behind it" if args.behind else "")
    )
    print(f"load average (1 min) at start {load0[0]:.1f}, at end {load1[0]:.1f}")
    print(f"render + encode (mp4v):        {t_render:7.1f} s  ({total / t_render:6.1f} frames/s)")
    print(
        f"plain sequential OpenCV:       {t_plain:7.1f} s  ({n_plain / t_plain:6.1f} frames/s), CPU {c_plain:6.1f} s"
    )
    print(
        f"calib.detect_all ({args.workers} threads):  {t_ours:7.1f} s  ({int(det.searched.sum()) / t_ours:6.1f} frames/s), "
        f"CPU {c_ours:6.1f} s"
    )
    print(
        f"calibrate (intrinsics + BA):   {t_cal:7.1f} s, CPU {c_cal:6.1f} s, on {int(det.seen.sum())} board views, "
        f"{rep.distortion} distortion, {len(det.rejected)} finds rejected, "
        f"{sum(len(c.dropped_views) for c in rep.cameras)} views dropped"
    )
    print(
        f"calibration (detection + calibrate): {t_ours + t_cal:6.1f} s  (target 90 s for 8 x 300 at 1080p); "
        f"CPU {c_ours + c_cal:6.1f} s, on {args.workers} idle cores ~ {c_ours / args.workers + c_cal:6.1f} s"
    )
    methods = collections.Counter()
    for c in range(len(det.names)):
        methods.update(det.method_counts(c))
    print(
        f"views per detector: {dict(sorted(methods.items()))}; bundle adjustment on {rep.frames_used} frames"
    )
    print(
        f"errors: focal {100 * err['focal_rel'].max():.3f} %, rotation {err['rotation_deg'].max():.3f} deg, "
        f"centres {err['centre_mm'].max():.2f} mm, RMS {rep.rms_px:.3f} px"
    )


if __name__ == "__main__":
    main()
