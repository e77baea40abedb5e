"""Video files: reading frames (OpenCV or PyAV, optionally decoded ahead in a thread) and writing
MP4s (H.264 through PyAV's libx264, or MPEG-4 part 2 through OpenCV).

Reading (:func:`read_video`, :func:`read_frame`, :func:`probe`): this module is the one place
mvbench opens a video to read it. Frames are numbered in decoding order from 0, as OpenCV's
``VideoCapture`` counts them; frames not asked for are decoded but never converted to BGR. Frames
come turned as they are shown (a phone's rotation metadata applied, OpenCV's default).

- ``backend="opencv"``: ``cv2.VideoCapture`` (FFmpeg inside); ``grab()`` for the frames skipped.
- ``backend="pyav"``: PyAV's FFmpeg bindings with FFmpeg's own decoding threads (``threads``: 0 =
  FFmpeg chooses, 1 = none; frame threading adds latency, slice threading does not).
- Both give the same BGR pixels (FFmpeg's swscale with the same settings; ``tests/test_video.py``).
  Which is faster depends on the codec and the free cores (BENCHMARKS.md, predict).

:func:`decode_ahead` runs any frame iterator in a background thread with a bounded queue, so the
next frames are decoded while the caller works on the current ones (FFmpeg releases the GIL).

Writing (:class:`VideoWriter`): one writer for every video mvbench makes (synthetic board and
infant videos, overlays), written atomically: frames go to a temporary file beside the target,
renamed onto it only when every frame was written, so a failure leaves nothing half-written behind.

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
import queue
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple, TypeVar

import numpy as np
from jaxtyping import Int, UInt8

from mvbench._atomic import atomic_path
from mvbench.errors import InputError

CODECS = ("h264", "mp4v")
BACKENDS = ("opencv", "pyav")
T = TypeVar("T")


class VideoInfo(NamedTuple):
    """What a video's header says: ``width``/``height`` in pixels as frames are shown, ``frames``
    (0 when it does not say), ``fps`` (0.0 when it does not say) and ``rotation_deg`` (the rotation
    its metadata asks for, applied to every frame read)."""

    width: int
    height: int
    frames: int
    fps: float
    rotation_deg: int


def read_video(
    path: str | os.PathLike,
    frame_index: Int[np.ndarray, " n"] | None = None,
    *,
    backend: str = "opencv",
    threads: int = 0,
    seek: bool = False,
) -> Iterator[tuple[int, UInt8[np.ndarray, "h w 3"]]]:
    """``(frame number, BGR image [H, W, 3] uint8)`` for ``frame_index`` (sorted on the way; None =
    every frame) of a video, decoded sequentially.

    Args:
        backend: ``opencv`` or ``pyav`` (module docstring).
        threads: decoder threads (0: the library's choice).
        seek: (``opencv`` only) seek to the first frame asked for instead of decoding up to it:
            faster for a late start, but not frame-exact with every codec (the default decodes).

    Yields:
        the frames asked for that the file has (frames past the end are absent).

    Raises:
        InputError: the file is missing or cannot be opened, or an unknown backend.
    """
    wanted = None if frame_index is None else np.asarray(frame_index, dtype=np.int64).reshape(-1)
    if wanted is not None and np.any(wanted[1:] <= wanted[:-1]):
        wanted = np.unique(wanted)
    if backend == "opencv":
        cap = _capture(Path(path), int(threads))
        if not cap.isOpened():
            raise InputError(path, "video not found or unreadable")
        return _opencv_frames(cap, wanted, seek)
    if backend == "pyav":
        return _read_pyav(Path(path), wanted, int(threads))
    raise InputError(path, f"unknown video backend {backend!r}; choose from {', '.join(BACKENDS)}")


def read_frame(path: str | os.PathLike, frame: int) -> UInt8[np.ndarray, "h w 3"] | None:
    """Frame ``frame`` of a video as BGR uint8, found by seeking (one frame of a long video), or
    None when the file cannot be read or is shorter."""
    import cv2

    cap = _capture(Path(path))
    try:
        if not cap.isOpened():
            return None
        if int(frame) > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, int(frame))
        ok, img = cap.read()
        return img if ok else None
    finally:
        cap.release()


def probe(path: str | os.PathLike) -> VideoInfo | None:
    """The header of a video (:class:`VideoInfo`), or None when it cannot be opened."""
    import cv2

    cap = _capture(Path(path))
    try:
        if not cap.isOpened():
            return None
        fps = cap.get(cv2.CAP_PROP_FPS)
        return VideoInfo(
            width=int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            height=int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            frames=max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0),
            fps=float(fps) if fps and fps > 0 else 0.0,
            rotation_deg=int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META) or 0)) % 360,
        )
    finally:
        cap.release()


def frame_count(path: str | os.PathLike) -> int:
    """Frames the container declares (0 when it does not say or cannot be opened)."""
    info = probe(path)
    return info.frames if info is not None else 0


def short_video_warning(
    path: str | os.PathLike,
    declared: int,
    wanted: Int[np.ndarray, " n"] | None,
    decoded: Int[np.ndarray, " m"],
) -> str | None:
    """The warning for a video that ends before its header says (a copy cut short, a recorder
    that stopped): None when every frame asked for (``wanted``; None: all ``declared``) below the
    declared length was decoded, else a line naming the file and the frames missing."""
    if declared <= 0:
        return None
    want = np.arange(declared) if wanted is None else np.asarray(wanted, dtype=np.int64)
    want = want[want < declared]
    got = np.asarray(decoded, dtype=np.int64)
    missing = want[~np.isin(want, got)]
    if not missing.size:
        return None
    last = int(got.max()) if got.size else -1
    frames = f"{missing.size} of {want.size} frames asked for, {int(missing[0])}–{int(missing[-1])}"
    return (
        f"{path}: the video declares {declared} frames but decoding stopped after frame {last} "
        f"({frames}, have no output): a truncated copy?"
    )


def _capture(path: Path, threads: int = 0):
    """An OpenCV ``VideoCapture`` of ``path`` (not opened when the file cannot be read), giving
    frames as shown: the only place mvbench opens one."""
    import cv2

    if threads > 0 and hasattr(cv2, "CAP_PROP_N_THREADS"):
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, threads])
    else:
        cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1)  # frames as shown (OpenCV's default, said once here)
    return cap


def _opencv_frames(cap, wanted: np.ndarray | None, seek: bool = False) -> Iterator[tuple[int, np.ndarray]]:
    import cv2

    try:
        k, frame = 0, 0
        if seek and wanted is not None and len(wanted) and wanted[0] > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, int(wanted[0]))
            frame = int(wanted[0])
        while wanted is None or k < len(wanted):
            if not cap.grab():
                return
            if wanted is None or frame == wanted[k]:
                ok, image = cap.retrieve()
                if ok:
                    yield frame, image
                k += 1
            frame += 1
    finally:
        cap.release()


def _read_pyav(path: Path, wanted: np.ndarray | None, threads: int) -> Iterator[tuple[int, np.ndarray]]:
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError):
        raise InputError(path, "video not found or unreadable") from None
    if not container.streams.video:
        container.close()
        raise InputError(path, "video not found or unreadable (no video stream)")
    stream = container.streams.video[0]
    stream.thread_type = "SLICE" if threads == 1 else "AUTO"
    stream.thread_count = threads
    return _pyav_frames(container, stream, wanted)


def _pyav_frames(container, stream, wanted: np.ndarray | None) -> Iterator[tuple[int, np.ndarray]]:
    import av

    try:
        k = 0
        if wanted is not None and not len(wanted):
            return
        try:
            for frame, picture in enumerate(container.decode(stream)):
                if wanted is None:
                    yield frame, picture.to_ndarray(format="bgr24")
                elif frame == wanted[k]:
                    yield frame, picture.to_ndarray(format="bgr24")
                    k += 1
                    if k == len(wanted):
                        return
        except av.error.FFmpegError:
            return  # a damaged tail ends the video, as OpenCV's grab() returning False does
    finally:
        container.close()


class _Failed:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


_DONE = object()


def decode_ahead(items: Iterator[T], depth: int = 8) -> Iterator[T]:
    """Run ``items`` (e.g. :func:`read_video`) in a background thread, up to ``depth`` items ahead.

    Yields the same items in the same order; an exception of the source is raised here, at the item
    where it happened. Closing this iterator early (``break``, an exception in the caller) stops
    the thread and closes the source.
    """
    q: queue.Queue = queue.Queue(maxsize=max(int(depth), 1))
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in items:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, raised there
            put(_Failed(exc))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=work, name="mvbench-decode-ahead", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, _Failed):
                raise item.exc
            yield item
    finally:
        stop.set()
        while thread.is_alive():  # drain, so a thread blocked on a full queue sees the stop
            try:
                q.get_nowait()
            except queue.Empty:
                pass
            thread.join(timeout=0.005)


class VideoWriter:
    """``with VideoWriter(path, fps) as w: w.write(frame)`` — the video appears at ``path`` when the
    block ends without an exception (see the module docstring for the codecs and options).

    Raises:
        InputError: naming ``path``: no frames, frames of different sizes, an unknown codec, or an
            encoder that does not open.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        fps: float,
        codec: str = "h264",
        crf: int = 20,
        preset: str = "veryfast",
        bitrate: int | None = None,
        gop: int | None = None,
    ) -> None:
        if codec not in CODECS:
            raise InputError(path, f"unknown video codec {codec!r}; choose from {', '.join(CODECS)}")
        if not fps > 0:
            raise InputError(path, f"frame rate must be > 0, got {fps}")
        self.path, self.fps, self.codec = Path(path), float(fps), codec
        self.crf, self.preset, self.bitrate, self.gop = int(crf), preset, bitrate, gop
        self.n_frames = 0
        self._first: tuple[int, ...] | None = None
        self._size: tuple[int, int] = (0, 0)
        self._tmp: Path | None = None  # the file the encoder writes, renamed onto ``path`` at the end
        self._stack = contextlib.ExitStack()
        self._container = self._stream = self._cv = None

    def __enter__(self) -> "VideoWriter":
        # atomic_path gives the temporary beside the target (renamed, with the usual file mode, when
        # the block succeeds), named ".mp4": FFmpeg picks the container by the extension
        self._tmp = self._stack.enter_context(atomic_path(self.path, suffix=".mp4"))
        return self

    def write(self, frame: UInt8[np.ndarray, "h w *c"]) -> None:
        """Append one frame (grey ``[H, W]`` or BGR ``[H, W, 3]`` uint8)."""
        img = np.asarray(frame)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
            raise InputError(
                self.path,
                f"frame {self.n_frames} is {img.dtype} {img.shape}; expected uint8 [H, W] or [H, W, 3]",
            )
        if self._first is None:
            self._open(img)
        elif img.shape != self._first:
            raise InputError(
                self.path,
                f"frame {self.n_frames} is {img.shape[1]}×{img.shape[0]}, "
                f"the first was {self._first[1]}×{self._first[0]}",
            )
        h, w = img.shape[:2]
        if (w, h) != self._size:
            pad = ((0, self._size[1] - h), (0, self._size[0] - w)) + (((0, 0),) if img.ndim == 3 else ())
            img = np.pad(img, pad)
        if self._cv is not None:
            self._cv.write(np.ascontiguousarray(img))
        else:
            import av

            vf = av.VideoFrame.from_ndarray(
                np.ascontiguousarray(img), format="gray" if img.ndim == 2 else "bgr24"
            )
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
            self._cv = cv2.VideoWriter(
                str(self._tmp), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self._size, params
            )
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
            self._close()
            if exc is not None:
                raise exc
            if self.n_frames == 0:
                raise InputError(self.path, "no frames to write")


def write_video(
    path: str | os.PathLike, frames: Iterable[UInt8[np.ndarray, "h w *c"]], fps: float, **options
) -> int:
    """Write ``frames`` to ``path`` with :class:`VideoWriter` (``options``: its codec settings);
    returns the number of frames."""
    with VideoWriter(path, fps, **options) as writer:
        for frame in frames:
            writer.write(frame)
    return writer.n_frames
