"""Models that run on video frames: decode only the sampled frames and hand them to a function.

A researcher's own model plugs in as ``module:mypkg.mymodel:factory`` where ``factory`` returns a
:class:`FrameModel` around a function ``fn(images, frame_index) -> KeypointSet`` (or ``None``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np
from jaxtyping import Int, UInt8

from mvbench.keypoints import KeypointSet

if TYPE_CHECKING:
    from mvbench.cohort import Recording


def read_frames(
    path: str | Path, frame_index: Int[np.ndarray, " n"]
) -> Iterator[tuple[int, UInt8[np.ndarray, "h w 3"]]]:
    """Decode the frames numbered ``frame_index`` (sorted on the way) from a video file
    (:func:`mvbench.video.read_video`, OpenCV).

    Frames are read sequentially and the ones in between only grabbed, not decoded (seeking in
    compressed video is not frame-exact with every codec).

    Yields:
        ``(frame number, image [H, W, 3] uint8 BGR)``; frames past the end are absent.

    Raises:
        InputError: the file is missing or cannot be opened.
    """
    from mvbench.video import read_video

    return read_video(path, frame_index)


class FrameModel:
    """A :class:`~mvbench.sources.ModelSource` that runs ``fn`` on ``<recording>/videos/<camera>.mp4``.

    Args:
        name: table label.
        fn: ``fn(images [T, H, W, 3] uint8 BGR, frame_index [T] int64) -> KeypointSet | None``, called
            once per recording and camera with the sampled frames only.
        fingerprint: optional string identifying the weights (cached results are reused while it
            is unchanged).
    """

    def __init__(self, name: str, fn: Callable, fingerprint: str = ""):
        self.name, self.fn, self._fingerprint = name, fn, fingerprint

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]
    ) -> KeypointSet | None:
        path = recording.video_path(camera)
        if not path.exists():
            return None
        frames = list(read_frames(path, frame_index))
        if not frames:
            return None
        numbers = np.array([f for f, _ in frames], dtype=np.int64)
        return self.fn(np.stack([im for _, im in frames]), numbers)

    def fingerprint(self, recording: Recording) -> str:
        return self._fingerprint
