"""The online loader: which frames, their crops, teacher labels and pose tokens, batch by batch.

Frames come from :class:`distill.sampling.Schedule` (interleaved recordings, stride, short runs,
per-recording cap) over the **training** subjects; a subject-level held-out tenth (at least one
subject, :func:`distill.sampling.split_subjects`) gives a fixed validation set. Each candidate frame:

1. crop box = the reference source's bbox (``keypoints/<reference_source>/<camera>.npz``), with
   crop-scale and shift jitter (training only; not for ``fixed_crop`` teachers);
2. teacher labels for that crop; the detection gate (score, mask area, frame edge) then the
   teacher gate (mask vs body segmentation) of :mod:`distill.gating`; a rejected frame is skipped
   and does not count toward the recording's cap;
3. the pose token from the feature source (a NaN token skips the frame), for training samples with
   a photometric draw (:mod:`distill.augment`; its own random stream, so labels and the schedule do
   not depend on it) handed to sources that take one.

A sample carries the crop camera (``K``; the full camera ``K_full``, ``dist``) and ``image_centre``
``[2]``, the full image's centre ``(W/2, H/2)`` (the calibration's image size) in crop px, which
SAM 3D Body's camera head with the ``image`` centre resolves its translation about
(:func:`distill.sam3dbody_head.image_centre_in_crop`).

Deterministic for a seed; :meth:`OnlineLoader.state_dict` (RNG + schedule cursors + counters) is
JSON-able and saved in checkpoints.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Sequence

import numpy as np

from distill.sampling import RecordingFrames, Schedule, split_subjects
from mvbench.errors import InputError

if TYPE_CHECKING:
    from mvbench.cohort import Cohort


@dataclasses.dataclass
class _RecInfo:
    recording: object
    K: dict  # camera → [3,3]
    dist: dict  # camera → [8] OpenCV distortion
    size: dict  # camera → (w, h)
    bbox: dict  # camera → (frame_index [T], bbox [T,4])


def build_index(
    cohort: Cohort, roles: Sequence[str], reference_source: str
) -> list[tuple[RecordingFrames, _RecInfo]]:
    """Every recording of sessions whose role is in ``roles``, with its frames that have a bbox.

    Raises:
        InputError: no such session, or a session without the reference keypoints.
    """
    from distill.truth import session_role
    from mvbench.lens import pad_dist

    out = []
    for session in cohort.sessions:
        if session_role(session) not in roles:
            continue
        rig = session.rig()
        for rec in session.recordings:
            frames, boxes = {}, {}
            for cam in session.cameras:
                path = rec.keypoint_path(reference_source, cam)
                if not path.is_file():
                    continue
                kp = rec.load(reference_source, cam)
                if kp.multi:  # the subject's detections, associated across the session's cameras
                    from mvbench.people import subject_detections

                    _, sets, _ = subject_detections(rec, reference_source)
                    kp = sets[list(session.cameras).index(cam)]
                if kp.bbox is None:
                    raise InputError(path, "has no 'bbox' (the loader crops from the reference bbox)")
                ok = (
                    np.all(np.isfinite(kp.bbox), axis=1)
                    & (kp.bbox[:, 2] > kp.bbox[:, 0])
                    & (kp.bbox[:, 3] > kp.bbox[:, 1])
                )
                frames[cam] = kp.frame_index[ok]
                boxes[cam] = (kp.frame_index[ok], kp.bbox[ok].astype(np.float64))
            fish = [c for c in frames if getattr(rig[c], "fisheye", False)]
            if fish:
                raise InputError(
                    session.calibration_path,
                    f"camera {fish[0]} is a fisheye; distillation's crop "
                    "projection models the OpenCV pinhole + distortion lens only",
                )
            if frames:
                info = _RecInfo(
                    rec,
                    {c: np.asarray(rig[c].K, np.float64) for c in frames},
                    {c: pad_dist(np.asarray(rig[c].dist, np.float64)) for c in frames},
                    {c: tuple(rig[c].size) for c in frames},
                    boxes,
                )
                out.append((RecordingFrames(rec.id, session.subject, frames), info))
    if not out:
        raise InputError(
            cohort.path,
            f"no recording in a session with role {' / '.join(roles)} has '{reference_source}' keypoints",
        )
    return out


def jitter_bbox(
    bbox: np.ndarray, rng: np.random.Generator, scale_jitter: float, shift_jitter: float
) -> np.ndarray:
    """Scale ``[4]`` x0 y0 x1 y1 about its centre by ``exp(U(−s, s))`` and shift by ``U(−t, t)·size``."""
    x0, y0, x1, y1 = bbox
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    half = np.array([(x1 - x0) / 2, (y1 - y0) / 2])
    s = np.exp(rng.uniform(-scale_jitter, scale_jitter)) if scale_jitter > 0 else 1.0
    c = c + (rng.uniform(-shift_jitter, shift_jitter, 2) * 2 * half if shift_jitter > 0 else 0.0)
    return np.concatenate([c - s * half, c + s * half])


def _full_frame_mask(mask: np.ndarray, crop, size) -> np.ndarray:
    """The crop's ``[H, W]`` infant mask painted into a full frame ``[h, w]`` bool (each crop pixel
    fills its footprint of ``box_w / W`` full-image px), for the detection gate's area and edge tests."""
    w, h = size
    H, W = mask.shape
    full = np.zeros((h, w), bool)
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return full
    step = float(crop.box[2]) / W
    centres = np.asarray(crop.to_full(np.stack([xs, ys], -1).astype(np.float64)))
    off = np.arange(-step / 2, step / 2 + 1e-9, 1.0) if step > 1 else np.zeros(1)
    u = np.round(centres[:, 0, None, None] + off[None, None, :]).astype(int)
    v = np.round(centres[:, 1, None, None] + off[None, :, None]).astype(int)
    u, v = np.broadcast_arrays(u, v)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    full[v[ok], u[ok]] = True
    return full


class OnlineLoader:
    """Batches of accepted training frames, plus a fixed validation set.

    Args:
        cfg: :class:`distill.config.Config`.
        cohort: a loaded :class:`mvbench.cohort.Cohort`.
        teacher: a teacher (:mod:`distill.teachers`); features: a feature source.
    """

    def __init__(self, cfg, cohort, teacher, features):
        self.cfg = cfg
        self.teacher, self.features = teacher, features
        self.crop_hw = tuple(cfg.data.crop_hw)
        index = build_index(cohort, cfg.data.roles, cfg.data.reference_source)
        train_s, val_s = split_subjects(
            [r.subject for r, _ in index], cfg.loader.val_fraction, cfg.train.seed
        )
        self.train_subjects, self.val_subjects = train_s, val_s
        self._info = {r.key: info for r, info in index}
        self._train = [r for r, _ in index if r.subject in train_s]
        self._val = [r for r, _ in index if r.subject in val_s]
        L = cfg.loader
        self.schedule = Schedule(
            self._train, L.stride, L.run_length, L.recording_cap, L.interleave, cfg.train.seed
        )
        self._rng = np.random.default_rng([cfg.train.seed, 17])
        self._aug_rng = np.random.default_rng([cfg.train.seed, 23])
        self.counts = {
            "accepted": 0,
            "rejected_detection": 0,
            "rejected_teacher": 0,
            "no_label": 0,
            "no_token": 0,
        }
        self._val_cache: list | None = None

    # -- state --------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return dict(
            schedule=self.schedule.state_dict(),
            rng=self._rng.bit_generator.state,
            aug_rng=self._aug_rng.bit_generator.state,
            counts=dict(self.counts),
        )

    def load_state_dict(self, state: dict) -> None:
        self.schedule.load_state_dict(state["schedule"])
        self._rng.bit_generator.state = state["rng"]
        if "aug_rng" in state:
            self._aug_rng.bit_generator.state = state["aug_rng"]
        self.counts = dict(state["counts"])

    # -- one frame ----------------------------------------------------------------------------
    def make_sample(
        self,
        key: str,
        camera: str,
        frame: int,
        rng: np.random.Generator | None,
        aug_rng: np.random.Generator | None = None,
    ) -> dict[str, np.ndarray] | None:
        """Crop, label, gate and tokenise one frame; ``(sample dict, None)`` or ``(None, reason)``.

        ``rng`` draws the crop jitter (None: no jitter); ``aug_rng`` the photometric augmentation
        handed to feature sources that take one (None: none). The sample's ``augment`` records it."""
        from distill import gating
        from distill.crop import CropCamera
        from distill.sam3dbody_head import image_centre_in_crop

        info = self._info[key]
        fi, boxes = info.bbox[camera]
        pos = int(np.searchsorted(fi, frame))
        if pos >= len(fi) or fi[pos] != frame:
            return None, "no_label"
        bbox = boxes[pos]
        if rng is not None and not self.teacher.fixed_crop:
            bbox = jitter_bbox(
                bbox, rng, self.cfg.loader.crop_scale_jitter, self.cfg.loader.crop_shift_jitter
            )
        label = self.teacher.label(info.recording, camera, frame, bbox, self.crop_hw)
        if label is None:
            return None, "no_label"
        crop = CropCamera.from_bbox(np.asarray(label.bbox, np.float64), info.K[camera], size=self.crop_hw)
        g = self.cfg.gate
        full = _full_frame_mask(label.mask, crop, info.size[camera])
        if not gating.accept_detection(
            label.det_score,
            full,
            min_score=g.min_score,
            min_mask_px=g.min_mask_px,
            edge_margin_px=g.edge_margin_px,
        ):
            return None, "rejected_detection"
        if not gating.accept_teacher(
            label.mask, label.segmentation, min_iou=g.min_iou, min_inside=g.min_inside
        ):
            return None, "rejected_teacher"
        aug = None
        if aug_rng is not None and getattr(self.features, "takes_augment", False):
            from distill.augment import sample_photometric

            L = self.cfg.loader
            aug = sample_photometric(
                aug_rng, L.brightness_jitter, L.contrast_jitter, L.colour_jitter, L.blur_max_px
            )
        kw = {"augment": [aug]} if getattr(self.features, "takes_augment", False) else {}
        tok = self.features.tokens(
            info.recording, camera, np.array([frame]), np.asarray(label.bbox)[None], **kw
        )[0]
        if not np.all(np.isfinite(tok)):
            return None, "no_token"
        return dict(
            tokens=np.asarray(tok, np.float32),
            K=np.asarray(crop.K, np.float32),
            K_full=np.asarray(info.K[camera], np.float32),
            dist=np.asarray(info.dist[camera], np.float32),
            image_centre=np.asarray(image_centre_in_crop(crop, info.size[camera]), np.float32),
            keypoints=label.keypoints,
            depth=label.depth,
            normals=label.normals,
            segmentation=label.segmentation,
            mask=label.mask,
            det_score=np.float32(label.det_score),
            meta=(key, camera, int(frame)),
            augment=aug,
        ), None

    # -- batches ------------------------------------------------------------------------------
    def next_batch(self, n: int) -> dict:
        """``n`` accepted training samples, stacked (see :func:`stack`)."""
        out, misses = [], 0
        while len(out) < n:
            rec, cam, frame = self.schedule.next()
            sample, reason = self.make_sample(
                self.schedule.recordings[rec].key, cam, frame, self._rng, self._aug_rng
            )
            if sample is None:
                self.counts[reason] += 1
                misses += 1
                if misses > self.cfg.loader.max_rejections:
                    raise InputError(
                        None,
                        f"the loader rejected {misses} frames in a row ({self.counts}); "
                        "check the gate thresholds in [gate] and the teacher",
                    )
                continue
            misses = 0
            self.schedule.accept(rec)
            self.counts["accepted"] += 1
            out.append(sample)
        return stack(out)

    def validation_batches(self, n_batches: int, batch_size: int) -> list[dict]:
        """A fixed validation set from the held-out subjects (no jitter; the same on every call)."""
        if self._val_cache is None:
            self._val_cache = []
            if self._val:
                L = self.cfg.loader
                sched = Schedule(
                    self._val, L.stride, L.run_length, L.recording_cap, L.interleave, self.cfg.train.seed + 1
                )
                samples, tries = [], 0
                while len(samples) < n_batches * batch_size and tries < 20 * n_batches * batch_size + 100:
                    rec, cam, frame = sched.next()
                    tries += 1
                    s, _ = self.make_sample(sched.recordings[rec].key, cam, frame, None)
                    if s is not None:
                        sched.accept(rec)
                        samples.append(s)
                self._val_cache = [
                    stack(samples[i : i + batch_size])
                    for i in range(0, len(samples) - batch_size + 1, batch_size)
                ]
        return self._val_cache


def stack(samples: list[dict]) -> dict:
    """Stack per-sample dicts into arrays with a leading batch axis; ``meta`` and ``augment`` stay lists."""
    out = {k: np.stack([s[k] for s in samples]) for k in samples[0] if k not in ("meta", "augment")}
    out["meta"] = [s["meta"] for s in samples]
    out["augment"] = [s.get("augment") for s in samples]
    return out
