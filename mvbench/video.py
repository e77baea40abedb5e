"""Writing MP4 videos: H.264 through PyAV (FFmpeg's libx264) or MPEG-4 part 2 through OpenCV.

One writer for every video mvbench makes (synthetic board and infant videos, overlays), written
atomically: frames go to a temporary file beside the target, renamed onto it only when every
frame was written, so a failure leaves nothing half-written behind.

- ``codec="h264"`` (PyAV, ``libx264``, 4:2:0): what phones, browsers and players play, and at equal
  quality about a third of mp4v's bytes (measured on the synthetic board videos: ~7.5 MB against
  12.4 MB per 8-camera session at 8 Mbit/s mp4v with an equal or better calibration, BENCHMARKS.md);
  quality by ``crf`` (lower: better, 18–23 usual) and encoder speed by ``preset``; one encoder
  thread, so the bytes do not depend on the machine. opencv-python's
  wheels cannot write it (no libx264), PyAV's can.
- ``codec="mp4v"`` (OpenCV's ``VideoWriter``): MPEG-4 part 2, what every OpenCV build writes; rate
  by ``bitrate`` (bit/s; None: OpenCV's default, ~12 Mbit/s at 1080p) and ``gop`` (frames between
  key frames; None: 12).

Frames are ``[H, W]`` grey or ``[H, W, 3]`` BGR uint8, all of one size; odd sizes are padded by one
black row or column (4:2:0 chroma needs even ones). OpenCV's ``VideoCapture`` reads both codecs.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from jaxtyping import UInt8

from mvbench._atomic import atomic_path
from mvbench.errors import InputError

CODECS = ("h264", "mp4v")


class VideoWriter:
    """``with VideoWriter(path, fps) as w: w.write(frame)`` — the video appears at ``path`` when the
    block ends without an exception (see the module docstring for the codecs and options).

    Raises:
        InputError: naming ``path``: no frames, frames of different sizes, an unknown codec, or an
            encoder that does not open.
    """

    def __init__(self, path: str | os.PathLike, fps: float, codec: str = "h264", crf: int = 20,
                 preset: str = "veryfast", bitrate: int | None = None, gop: int | None = None) -> None:
        if codec not in CODECS:
            raise InputError(path, f"unknown video codec {codec!r}; choose from {', '.join(CODECS)}")
        if not fps > 0:
            raise InputError(path, f"frame rate must be > 0, got {fps}")
        self.path, self.fps, self.codec = Path(path), float(fps), codec
        self.crf, self.preset, self.bitrate, self.gop = int(crf), preset, bitrate, gop
        self.n_frames = 0
        self._first: tuple[int, ...] | None = None
        self._size: tuple[int, int] = (0, 0)
        self._tmp: Path | None = None
        self._stack = contextlib.ExitStack()
        self._container = self._stream = self._cv = None

    def __enter__(self) -> "VideoWriter":
        # atomic_path gives the temporary beside the target (renamed, with the usual file mode, when
        # the block succeeds); the encoders write to a ".mp4" name next to it (FFmpeg picks the
        # container by the extension) that replaces it once every frame is in
        self._target_tmp = self._stack.enter_context(atomic_path(self.path))
        self._tmp = self._target_tmp.with_suffix(".mp4")
        return self

    def write(self, frame: UInt8[np.ndarray, "h w *c"]) -> None:
        """Append one frame (grey ``[H, W]`` or BGR ``[H, W, 3]`` uint8)."""
        img = np.asarray(frame)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
            raise InputError(self.path, f"frame {self.n_frames} is {img.dtype} {img.shape}; "
                                        "expected uint8 [H, W] or [H, W, 3]")
        if self._first is None:
            self._open(img)
        elif img.shape != self._first:
            raise InputError(self.path, f"frame {self.n_frames} is {img.shape[1]}×{img.shape[0]}, "
                                        f"the first was {self._first[1]}×{self._first[0]}")
        h, w = img.shape[:2]
        if (w, h) != self._size:
            pad = ((0, self._size[1] - h), (0, self._size[0] - w)) + (((0, 0),) if img.ndim == 3 else ())
            img = np.pad(img, pad)
        if self._cv is not None:
            self._cv.write(np.ascontiguousarray(img))
        else:
            import av

            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="gray" if img.ndim == 2 else "bgr24")
            for packet in self._stream.encode(vf):
                self._container.mux(packet)
        self.n_frames += 1

    def _open(self, img: np.ndarray) -> None:
        h, w = img.shape[:2]
        self._first, self._size = img.shape, (w + w % 2, h + h % 2)
        if self.codec == "mp4v":
            import cv2

            params = [cv2.VIDEOWRITER_PROP_IS_COLOR, int(img.ndim == 3)]
            if self.bitrate is not None:
                params += [cv2.VIDEOWRITER_PROP_BITRATE, int(self.bitrate)]
            if self.gop is not None:
                params += [cv2.VIDEOWRITER_PROP_GOP_SIZE, int(self.gop)]
            self._cv = cv2.VideoWriter(str(self._tmp), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"), self.fps,
                                       self._size, params)
            if not self._cv.isOpened():
                raise InputError(self.path, "cv2.VideoWriter could not open an mp4v writer")
            return
        import av
        from fractions import Fraction

        self._container = av.open(str(self._tmp), "w", format="mp4")
        rate = Fraction(self.fps).limit_denominator(1001)
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width, self._stream.height = self._size
        self._stream.pix_fmt = "yuv420p"
        # one encoder thread: x264's output depends on its thread count, so a video is the same bytes
        # on every machine (callers encode several videos in parallel instead)
        self._stream.options = {"crf": str(self.crf), "preset": self.preset, "threads": "1"}

    def _close(self) -> None:
        if self._cv is not None:
            self._cv.release()
            self._cv = None
        if self._container is not None:
            try:
                if self._stream is not None and self.n_frames:
                    for packet in self._stream.encode():
                        self._container.mux(packet)
            finally:
                self._container.close()
                self._container = self._stream = None

    def __exit__(self, exc_type, exc, tb) -> None:
        with self._stack:  # atomic_path: the temporary becomes the target only if this block does not raise
            try:
                self._close()
                if exc is not None:
                    raise exc
                if self.n_frames == 0:
                    raise InputError(self.path, "no frames to write")
                os.replace(self._tmp, self._target_tmp)
            finally:
                self._tmp.unlink(missing_ok=True)


def write_video(path: str | os.PathLike, frames: Iterable[UInt8[np.ndarray, "h w *c"]], fps: float,
                **options) -> int:
    """Write ``frames`` to ``path`` with :class:`VideoWriter` (``options``: its codec settings);
    returns the number of frames."""
    with VideoWriter(path, fps, **options) as writer:
        for frame in frames:
            writer.write(frame)
    return writer.n_frames
