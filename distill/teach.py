"""The teacher cache from real models (``mvbench distill teach``): pose + depth + normals +
segmentation run on each recording's sampled video frames, written in the schema of
:mod:`distill.teachers.cached` (one ``.npz`` per recording, camera and frame).

Per frame: the person box (``--boxes``) gives the crop (padding 1.25, aspect 0.75, ``crop_hw``);
the pose model's Goliath-308 keypoints are mapped from image px into that crop; the dense maps are
predicted on the same crop and resampled to ``crop_hw``. No instance-segmentation detector runs
here, so the infant ``mask`` is the teacher segmentation's foreground: classes other than 0
(background) and other than ``mask_exclude`` (configuration: class ids differ between Sapiens 1
and 2, DESIGN §5). ``det_score`` is the detector's score (``--boxes detector.onnx``, or a CSV
``score`` column), else 1;
``touches_edge`` is whether the box reaches the frame border; ``depth`` is NaN and ``normals`` 0
off the mask. Frames without a box are skipped (counted).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Sequence

import numpy as np
from jaxtyping import UInt8

from distill.teachers.base import TeacherLabel
from distill.teachers.cached import label_path, write_label
from mvbench.cohort import load_cohort
from mvbench.layouts import convert
from mvbench.models.affine import apply_affine
from mvbench.models.dense import DenseModel, crop_matrices
from mvbench.models.topdown import TopDownModel, iter_frames


@dataclasses.dataclass
class TeachSummary:
    written: int = 0
    kept: int = 0
    no_box: int = 0
    no_video: int = 0


def teach_labels(pose: TopDownModel, depth: DenseModel, normals: DenseModel, seg: DenseModel,
                 images: UInt8[np.ndarray, "N H W 3"], bbox: np.ndarray, crop_hw: tuple[int, int] = (256, 192),
                 mask_exclude: Sequence[int] = (), det_score: np.ndarray | None = None) -> list[TeacherLabel | None]:
    """Labels for N frames (``images``, ``bbox [N, 4]``, optional ``det_score [N]``, else 1); None
    where the box is NaN."""
    H, W = crop_hw
    ok = np.isfinite(bbox).all(axis=1)
    out: list[TeacherLabel | None] = [None] * len(bbox)
    if not ok.any():
        return out
    idx = np.flatnonzero(ok)
    imgs = [images[i] for i in idx]
    b = bbox[idx]
    kp = pose.infer(imgs, b)  # [n, J, 3] image px
    kp = convert(kp, pose.config.layout, "goliath308")
    kp[..., 2] = np.nan_to_num(kp[..., 2])
    M = crop_matrices(b, (W, H))
    kp[..., :2] = apply_affine(M, kp[..., :2].astype(np.float64))
    d = depth.infer(imgs, b, crop_hw)
    n = normals.infer(imgs, b, crop_hw)
    s = seg.infer(imgs, b, crop_hw)
    mask = (s != 0) & ~np.isin(s, np.asarray(tuple(mask_exclude), np.int32))
    d = np.where(mask, d, np.nan)
    n = np.where(mask[..., None], n, 0.0)
    full_px_per_crop_px = 1.0 / (M[:, 0, 0] * M[:, 1, 1])
    for k, i in enumerate(idx):
        fh, fw = images[i].shape[:2]
        x0, y0, x1, y1 = b[k]
        out[i] = TeacherLabel(keypoints=kp[k], depth=d[k], normals=n[k], segmentation=s[k], mask=mask[k],
                              det_score=1.0 if det_score is None else float(det_score[i]), bbox=b[k].astype(np.float32),
                              mask_area_px=float(mask[k].sum() * full_px_per_crop_px[k]),
                              touches_edge=bool(x0 <= 0 or y0 <= 0 or x1 >= fw - 1 or y1 >= fh - 1))
    return out


def teach_cohort(cohort_path: str | os.PathLike, out: str | os.PathLike, pose: TopDownModel, depth: DenseModel,
                 normals: DenseModel, seg: DenseModel, boxes: Any, *, crop_hw: tuple[int, int] = (256, 192),
                 mask_exclude: Sequence[int] = (), stride: int = 10, force: bool = False,
                 on_frames: Callable[[int], None] | None = None) -> TeachSummary:
    """Write the cache for every recording and camera with a video (sampled frames, ``% stride``).

    Resumable: a frame whose label file exists is kept unless ``force``.
    """
    cohort = load_cohort(cohort_path)
    summary = TeachSummary()
    batch = max(pose.config.batch, 1)
    for rec in cohort.recordings:
        for cam in rec.session.cameras:
            video = rec.video_path(cam)
            if not video.exists():
                summary.no_video += 1
                continue
            box_fn = boxes.for_camera(rec, cam)
            chunk = []

            def flush():
                frames = np.array([f for f, _ in chunk])
                images = [im for _, im in chunk]
                b = np.asarray(box_fn(frames, images), np.float64).reshape(len(frames), -1)
                labels = teach_labels(pose, depth, normals, seg, images, b[:, :4], crop_hw, mask_exclude,
                                      det_score=b[:, 4] if b.shape[1] > 4 else None)
                for f, label in zip(frames, labels):
                    if label is None:
                        summary.no_box += 1
                    else:
                        write_label(out, rec, cam, int(f), label)
                        summary.written += 1
                if on_frames is not None:
                    on_frames(len(frames))
                chunk.clear()

            for f, image in iter_frames(video, np.arange(0, 10**7, stride)):
                if not force and label_path(out, rec, cam, f).is_file():
                    summary.kept += 1
                    continue
                chunk.append((f, image))
                if len(chunk) >= batch:
                    flush()
            if chunk:
                flush()
    return summary
