"""Distillation heads as ``mvbench evaluate`` model sources (entry points in ``mvbench.models``).

``base`` is the untrained, "pretrained" base head (:mod:`distill.base_head`; a pure function of the
seeds in the default config, so it is the same on every run); ``checkpoint`` is a trained head read
from a checkpoint file or run directory. As specs: ``base``, ``base:config=TRAIN.toml``
(:func:`base_source`), ``checkpoint:RUN`` or the path ``RUN`` itself (:func:`checkpoint_source`). For each requested frame the source takes the frame's pose
token (synthetic encoder of the recording's ground truth, or the run's cached/callable feature
source), runs the head, poses the body (:func:`distill.body.forward`, camera frame, mm) and projects
its 308 keypoints through the session's calibrated camera (full OpenCV distortion) into the image.
Output: goliath308 2D keypoints (confidence 1) and camera-frame ``keypoints_3d``; frames without a
token are absent.

SAM 3D Body's head (``[model] head = "sam3dbody:CKPT"``) resolves its camera for each frame's crop
about its camera centre (:mod:`distill.sam3dbody_head`): for ``base`` the config's ``[model]
camera_centre``, for a checkpoint the centre the run recorded (``meta.camera_centre``); the ``image``
centre is the calibration's image size halved.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Int

from mvbench import _digest
from mvbench._digest import file_digest
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet

if TYPE_CHECKING:
    from distill.features.base import FeatureSource
    from mvbench.cohort import Recording


def _predict(head, rig, tokens, K_crop=None, crop_hw=None, image_centre=None):
    """``tokens [T, D]`` → camera-frame keypoints ``[T, 308, 3]`` mm (jit-compiled on first use).

    A head with a camera of its own (SAM 3D Body's) resolves it for each frame's crop ``K_crop [T,3,3]``
    of size ``crop_hw``, about the camera centre the head is set to (the full image's centre in crop
    px ``image_centre [T,2]`` for ``image``)."""
    import jax

    from distill.body import forward

    def run(h, r, t, K, c, hw):
        p = jax.vmap(h)(t)
        if hasattr(h, "resolve_camera"):
            p = jax.vmap(lambda q, Kq, cq: h.resolve_camera(q, Kq, hw, image_centre=cq))(p, K, c)
        return jax.vmap(lambda q: forward(r, q).keypoints)(p)

    global _predict_jit
    if _predict_jit is None:
        _predict_jit = jax.jit(run, static_argnums=5)
    if K_crop is None:
        K_crop = np.broadcast_to(np.eye(3, dtype=np.float32), (len(tokens), 3, 3))
    if image_centre is None:
        image_centre = np.asarray(K_crop)[:, :2, 2]
    return _predict_jit(
        head, rig, tokens, K_crop, image_centre, None if crop_hw is None else tuple(int(x) for x in crop_hw)
    )


_predict_jit = None


class HeadSource:
    """A pose head + feature source as a model source.

    Args:
        name: table label; head: the pose head; cfg: the run's config (rig, features, reference);
        fingerprint_key: a string that changes whenever the head does.
    """

    def __init__(self, name: str, head, cfg, fingerprint_key: str):
        from distill import components

        self.name = name
        self.head, self.cfg = head, cfg
        self.rig = components.student_body(cfg)
        self._features = None
        self._key = f"{fingerprint_key}|{components.asset_digest(cfg)}"

    @property
    def features(self) -> FeatureSource:
        if self._features is None:
            from distill import components

            self._features = components.make_features(self.cfg, self.rig)
        return self._features

    def fingerprint(self, recording: Recording) -> str:
        gt = Path(recording.ground_truth_path)
        stamp = file_digest(gt) if gt.is_file() else ""
        enc = getattr(self.features, "encoder", None)
        code = "" if enc is None else _digest.key(np.asarray(enc.A), np.asarray(enc.shift))
        return _digest.key(f"{self._key}|{code}|{stamp}")[:16]

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " T"]
    ) -> KeypointSet | None:
        """2D (image px) and camera-frame 3D (mm) goliath308 keypoints at the requested frames."""
        import jax.numpy as jnp

        from mvbench.lens import project_camera_frame

        fi = np.asarray(frame_index, np.int64)
        if fi.size == 0:
            return None
        rig_cams = recording.session.rig()
        if camera not in rig_cams.names:
            return None
        cam = rig_cams[camera]
        bbox = self._bboxes(recording, camera, fi)
        tok = self.features.tokens(recording, camera, fi, bbox)
        ok = np.all(np.isfinite(tok), axis=1)
        if not ok.any():
            return None
        K_crop, centre, hw = None, None, None
        if hasattr(self.head, "resolve_camera"):
            from distill.crop import CropCamera
            from distill.sam3dbody_head import image_centre_in_crop

            hw = tuple(int(x) for x in self.cfg.data.crop_hw)
            crops = [CropCamera.from_bbox(b, np.asarray(cam.K), size=hw) for b in bbox[ok]]
            K_crop = np.stack([c.K for c in crops]).astype(np.float32)
            centre = np.stack([image_centre_in_crop(c, cam.size) for c in crops]).astype(np.float32)
        kp3d = np.asarray(_predict(self.head, self.rig, jnp.asarray(tok[ok]), K_crop, hw, centre), np.float64)
        uv = project_camera_frame(kp3d, np.asarray(cam.K), np.asarray(cam.dist))
        behind = ~(kp3d[..., 2] > 1.0)  # also NaN (a frame without a crop box for the camera head)
        uv[behind] = np.nan
        conf = np.where(behind, 0.0, 1.0)[..., None]
        return KeypointSet(
            np.concatenate([uv, conf], -1).astype(np.float32),
            fi[ok],
            "goliath308",
            keypoints_3d=kp3d.astype(np.float32),
            bbox=bbox[ok].astype(np.float32),
        )

    def _bboxes(self, recording, camera, fi) -> np.ndarray:
        """The reference source's bbox at each frame (NaN where it has none); with several people
        per camera, the subject's (:func:`mvbench.people.subject_detections`)."""
        out = np.full((len(fi), 4), np.nan)
        path = recording.keypoint_path(self.cfg.data.reference_source, camera)
        if path.is_file():
            kp = recording.load(self.cfg.data.reference_source, camera)
            if kp.multi:
                from mvbench.people import subject_detections

                _, sets, _ = subject_detections(recording, self.cfg.data.reference_source)
                kp = sets[list(recording.session.cameras).index(camera)]
            if kp is not None and kp.bbox is not None:
                pos = np.clip(np.searchsorted(kp.frame_index, fi), 0, len(kp.frame_index) - 1)
                hit = kp.frame_index[pos] == fi
                out[hit] = kp.bbox[pos[hit]]
        return out


def base_source(config: str | None = None) -> HeadSource:
    """The untrained base head (entry point ``base``); ``config`` = optional trainer TOML whose
    [features], [data] mesh and [train] base_seed to use (default: the defaults)."""
    from distill import components
    from distill.config import Config, dump_config, load_config

    cfg = load_config(config) if config else Config()
    head = components.base_head_for(cfg)
    return HeadSource("base", head, cfg, _head_digest(head, dump_config(cfg)))


def checkpoint_source(path: str | os.PathLike) -> HeadSource:
    """A trained head from a checkpoint file or run directory (entry point ``checkpoint``)."""
    from distill import checkpoint as ckpt
    from distill import components
    from distill.config import config_from_text

    p = ckpt.latest_checkpoint(path)
    if p is None:
        raise InputError(path, "no distillation checkpoint (step_*.npz) found here")
    ck = ckpt.Checkpoint(p)
    base_dir = _run_base_dir(p)
    cfg = config_from_text(ck.config_text, base_dir=base_dir)
    head = ck.head(components.base_head_for(cfg))
    digest = _head_digest(head, ck.config_text)
    name = Path(path).name if Path(path).is_dir() else p.stem
    return HeadSource(name or "checkpoint", head, cfg, digest)


def _head_digest(head, config_text: str) -> str:
    """Changes whenever the head's arrays or the config (features, rig) change."""
    import jax

    centre = getattr(
        head, "centre", ""
    )  # SAM 3D Body's camera centre: a static setting, not among the leaves
    return _digest.key(config_text, centre, *(np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(head)))


def _run_base_dir(p: Path) -> str:
    """Relative cached-source paths in a stored config resolve against the run's original config
    folder when known; else the run directory."""
    run = p.parent.parent if p.parent.name == "checkpoints" else p.parent
    return str(run)
