"""Frame sampling (every frame with ``frame_index % stride == 0``) and the alignment of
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


def align_frames(
    kp: KeypointSet, frames: np.ndarray, out2: np.ndarray | None = None, out3: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Place one camera's keypoints on the frame grid ``frames``.

    Args:
        kp: keypoints with any subset of frames (others are ignored).
        frames: ``[T]`` sorted target frame numbers.
        out2, out3: ``[T, J, 3]`` float32 arrays to fill in place (e.g. one camera of a stack);
            new ones when ``None`` (``out3`` only where ``kp`` has 3D).

    Returns:
        ``(kp2d [T, J, 3], kp3d [T, J, 3] | None)``; frames ``kp`` lacks are NaN (confidence NaN).
    """
    J, T = kp.keypoints.shape[1], len(frames)
    if out2 is None:
        out2 = np.empty((T, J, 3), dtype=np.float32)
    if kp.keypoints_3d is None:
        out3 = None
    elif out3 is None:
        out3 = np.empty((T, J, 3), dtype=np.float32)
    rows, pos = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if T and len(kp.frame_index):
        p = np.searchsorted(frames, kp.frame_index)
        p_c = np.clip(p, 0, T - 1)
        rows = np.flatnonzero(frames[p_c] == kp.frame_index)
        pos = p_c[rows]
    for out, src in ((out2, kp.keypoints), (out3, kp.keypoints_3d)):
        if out is None:
            continue
        if rows.size == T and (T == len(kp.frame_index)):  # the grid exactly: one copy, nothing to fill
            out[...] = src
            continue
        out[...] = np.nan
        out[pos] = src[rows]
    return out2, out3


def stack_cameras(
    sets: list[KeypointSet | None], frames: np.ndarray, layout: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """Stack per-camera sets (``None`` = camera missing) in ``layout`` onto ``[C, T, J, 3]``.

    Returns:
        ``(kp2d [C, T, J, 3], kp3d [C, T, J, 3] | None)``; missing cameras/frames are NaN; ``kp3d``
        is ``None`` when no camera has 3D keypoints.
    """
    J = len(get_layout(layout))
    C, T = len(sets), len(frames)
    kp2d = np.empty((C, T, J, 3), dtype=np.float32)
    kp3d = None
    if any(kp is not None and kp.keypoints_3d is not None for kp in sets):
        kp3d = np.empty((C, T, J, 3), dtype=np.float32)
    for c, kp in enumerate(sets):
        if kp is None:
            kp2d[c] = np.nan
        else:
            align_frames(kp, frames, kp2d[c], None if kp3d is None else kp3d[c])
        if kp3d is not None and (kp is None or kp.keypoints_3d is None):
            kp3d[c] = np.nan
    return kp2d, kp3d
