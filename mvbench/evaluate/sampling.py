"""Frame sampling (DESIGN §6: every frame with ``frame_index % stride == 0``) and the alignment of
per-camera keypoint sets onto one ``[C, T, J, 3]`` array."""

from __future__ import annotations

import numpy as np

from mvbench.keypoints import KeypointSet
from mvbench.layouts import get_layout


def sampled_frames(frame_indices, stride: int = 10) -> np.ndarray:
    """Union of the given frame numbers that fall on the stride.

    Args:
        frame_indices: iterable of ``[T_c]`` int arrays (one per camera; ``None`` entries ignored).
        stride: keep ``frame_index % stride == 0``.

    Returns:
        ``[T]`` sorted unique int64 frame numbers (empty if none).
    """
    arrays = [np.asarray(f, dtype=np.int64) for f in frame_indices if f is not None]
    if not arrays:
        return np.zeros(0, dtype=np.int64)
    allf = np.unique(np.concatenate(arrays))
    return allf[allf % int(stride) == 0]


def align_frames(kp: KeypointSet, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Place one camera's keypoints on the frame grid ``frames``.

    Args:
        kp: keypoints with any subset of frames (others are ignored).
        frames: ``[T]`` sorted target frame numbers.

    Returns:
        ``(kp2d [T, J, 3], kp3d [T, J, 3] | None)``; frames ``kp`` lacks are NaN (confidence NaN).
    """
    J = kp.keypoints.shape[1]
    out2 = np.full((len(frames), J, 3), np.nan, dtype=np.float32)
    out3 = None if kp.keypoints_3d is None else np.full((len(frames), J, 3), np.nan, dtype=np.float32)
    if len(frames) and len(kp.frame_index):
        pos = np.searchsorted(frames, kp.frame_index)
        pos_c = np.clip(pos, 0, len(frames) - 1)
        hit = frames[pos_c] == kp.frame_index
        out2[pos_c[hit]] = kp.keypoints[hit]
        if out3 is not None:
            out3[pos_c[hit]] = kp.keypoints_3d[hit]
    return out2, out3


def stack_cameras(sets: list[KeypointSet | None], frames: np.ndarray, layout: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Stack per-camera sets (``None`` = camera missing) in ``layout`` onto ``[C, T, J, 3]``.

    Returns:
        ``(kp2d [C, T, J, 3], kp3d [C, T, J, 3] | None)``; missing cameras/frames are NaN; ``kp3d``
        is ``None`` when no camera has 3D keypoints.
    """
    J = len(get_layout(layout))
    C, T = len(sets), len(frames)
    kp2d = np.full((C, T, J, 3), np.nan, dtype=np.float32)
    kp3d = None
    for c, kp in enumerate(sets):
        if kp is None:
            continue
        a2, a3 = align_frames(kp, frames)
        kp2d[c] = a2
        if a3 is not None:
            if kp3d is None:
                kp3d = np.full((C, T, J, 3), np.nan, dtype=np.float32)
            kp3d[c] = a3
    return kp2d, kp3d
