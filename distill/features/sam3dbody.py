"""Pose tokens (and base predictions) from the real SAM 3D Body, as a ``module:`` feature source.

Use in a trainer config (live: every crop goes through the model)::

    [data]
    features = "module:distill.features.sam3dbody:factory:checkpoint=/w/sam-3d-body/model.ckpt,mhr_path=/w/assets,cache=/w/tokens"

or dump once and train on the cache (``features = "cached:/w/tokens"``)::

    python -c "from distill.features.sam3dbody import dump, SAM3DBodyRunner; \\
               dump('cohort', '/w/tokens', SAM3DBodyRunner('/w/sam-3d-body/model.ckpt', '/w/assets'))"

What runs: SAM 3D Body's own estimator (``sam_3d_body.SAM3DBodyEstimator.process_one_image``, body
decoder only) on the full frame with the crop's bbox and the session camera's intrinsics; forward
hooks on ``head_pose`` and ``head_camera`` take the **final** decoder layer's pose token (the heads'
input) and the heads' raw outputs (``init_pose + proj(token)``, 519; ``init_camera + proj(token)``,
3) — the base prediction of the released model. Needs the ``sam_3d_body`` package, torch and the
gated checkpoint; none can be installed here, so :class:`SAM3DBodyRunner` was **not run** in this
repository's tests (the cropping, frame reading, caching and schema are, with a test-built runner).

Cache schema (``DIR/<subject>/<session>/<recording>/<camera>.npz``; what
:class:`distill.features.cached.CachedFeatures` reads, plus extra keys it ignores):

| key | shape | meaning |
| --- | --- | --- |
| ``tokens`` | float32 (T, D) | final pose token (D = 1024 for the released model) |
| ``frame_index`` | int64 (T,) | frame numbers |
| ``bbox`` | float32 (T, 4) | the crop the token is for: ``(x0, y0, x1, y1)`` full-image px as given to the model (it pads by 1.25 and fixes the aspect to 0.75 itself) |
| ``base_params`` | float32 (T, 522) | raw head outputs: 519 pose (:data:`distill.sam3dbody.LAYOUT`) + camera ``(s, tx, ty)`` |
| ``cam_K`` | float32 (3, 3) | the intrinsics given to the model (its focal length enters the camera head) |
| ``cam_centre`` | str | the camera head's centre the model used: ``intrinsics`` or ``image`` (its config's ``MODEL.DECODER.USE_INTRIN_CENTER``) |
| ``image_wh`` | int64 (2,) | the full frame's width and height (the ``image`` centre is half of it) |

With ``bbox``, ``cam_K``, ``cam_centre`` and ``image_wh`` recorded, the camera head's output maps
back to the image: :meth:`distill.sam3dbody_head.SAM3DHead.resolve_camera` with the crop
intrinsics of that bbox and, for the ``image`` centre,
:func:`distill.sam3dbody_head.image_centre_in_crop`. One file holds one centre: merging frames
made with the other is refused.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int, UInt8

from mvbench import io
from mvbench.errors import InputError

if TYPE_CHECKING:
    from mvbench.cohort import Recording


class SAM3DBodyRunner:
    """The real model: ``run(image_rgb [H,W,3] uint8, boxes [N,4], K [3,3]) -> (tokens [N,D], base [N,522])``.

    Args:
        checkpoint: SAM 3D Body ``model.ckpt`` (its ``model_config.yaml`` beside it or one folder up).
        mhr_path: the MHR assets folder SAM 3D Body loads.
        device: torch device.
    """

    def __init__(self, checkpoint, mhr_path: str = "", device: str = "cpu"):
        try:
            import torch
            from sam_3d_body import SAM3DBodyEstimator
            from sam_3d_body.build_models import load_sam_3d_body
        except ImportError as exc:
            raise InputError(
                checkpoint, f"SAM 3D Body is not installed ({exc}); install its package and torch"
            ) from None
        self._torch = torch
        model, cfg = load_sam_3d_body(str(checkpoint), device=device, mhr_path=str(mhr_path))
        self.model = model
        self.estimator = SAM3DBodyEstimator(model, cfg)
        self.token_dim = int(cfg.MODEL.DECODER.DIM)
        self.centre = "intrinsics" if cfg.MODEL.DECODER.get("USE_INTRIN_CENTER", False) else "image"
        self._pose, self._cam = [], []

        def pose_hook(module, args, kwargs, out):
            x = args[0]
            init = args[1] if len(args) > 1 else kwargs.get("init_estimate")
            pred = module.proj(x) + (init if init is not None else 0)
            self._pose.append((x.detach().float().cpu().numpy(), pred.detach().float().cpu().numpy()))

        def cam_hook(module, args, kwargs, out):
            self._cam.append(out.detach().float().cpu().numpy())

        model.head_pose.register_forward_hook(pose_hook, with_kwargs=True)
        model.head_camera.register_forward_hook(cam_hook, with_kwargs=True)

    def run(
        self,
        image_rgb: UInt8[np.ndarray, "H W 3"],
        boxes: Float[np.ndarray, "N 4"],
        K: Float[np.ndarray, "3 3"],
    ) -> tuple[Float[np.ndarray, "N D"], Float[np.ndarray, "N 522"]]:
        self._pose, self._cam = [], []
        cam_int = self._torch.as_tensor(np.asarray(K, np.float32))[None]
        self.estimator.process_one_image(
            np.asarray(image_rgb),
            bboxes=np.asarray(boxes, np.float32),
            cam_int=cam_int,
            inference_type="body",
        )
        if not self._pose or not self._cam:
            raise RuntimeError("SAM 3D Body ran but its heads were not called")
        tok, pose = self._pose[-1]  # the last decoder layer's call
        return tok, np.concatenate([pose, self._cam[-1]], -1)


class SAM3DBodyFeatures:
    """A feature source running ``runner`` on each requested frame's crop (optionally caching).

    Args:
        runner: an object with ``run(image_rgb, boxes, K) -> (tokens [N,D], base [N,522])``,
            ``token_dim`` and optionally ``centre`` (its camera head's centre; default the released
            config's, :data:`distill.sam3dbody_head.DEFAULT_CENTRE`) (:class:`SAM3DBodyRunner`, or a test's own).
        cache: folder to write every computed frame to (schema above; merged with what is there).
    """

    fixed_crop = False

    def __init__(self, runner, cache=None, name: str = "sam3dbody"):
        from distill.sam3dbody_head import DEFAULT_CENTRE

        self.runner = runner
        self.token_dim = int(runner.token_dim)
        self.centre = str(getattr(runner, "centre", DEFAULT_CENTRE))
        self.cache = None if cache is None else Path(cache)
        self.name = name

    def compute(
        self,
        recording: Recording,
        camera: str,
        frame_index: Int[np.ndarray, " T"],
        bbox: Float[np.ndarray, "T 4"],
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(tokens [T,D], base [T,522])``; NaN rows where the frame is missing or its bbox is NaN."""
        from mvbench.sources.video import read_frames

        fi = np.asarray(frame_index, np.int64)
        bbox = np.asarray(bbox, np.float64).reshape(len(fi), 4)
        tok = np.full((len(fi), self.token_dim), np.nan, np.float32)
        base = np.full((len(fi), 522), np.nan, np.float32)
        ok = np.all(np.isfinite(bbox), 1)
        if not ok.any():
            return tok, base
        K = np.asarray(recording.session.rig()[camera].K, np.float32)
        where = {int(f): i for i, f in enumerate(fi)}
        image_wh = None
        for f, image_bgr in read_frames(recording.video_path(camera), fi[ok]):
            i = where[int(f)]
            image_wh = (image_bgr.shape[1], image_bgr.shape[0])
            t, b = self.runner.run(image_bgr[..., ::-1], bbox[i][None], K)
            tok[i], base[i] = np.asarray(t, np.float32).reshape(-1), np.asarray(b, np.float32).reshape(-1)
        if self.cache is not None and image_wh is not None:
            write_cache(
                self.cache, recording, camera, fi, tok, base, bbox, CameraRecord(K, self.centre, image_wh)
            )
        return tok, base

    def tokens(
        self,
        recording: Recording,
        camera: str,
        frame_index: Int[np.ndarray, " T"],
        bbox: Float[np.ndarray, "T 4"],
    ) -> np.ndarray:
        return self.compute(recording, camera, frame_index, bbox)[0]


@dataclasses.dataclass(frozen=True)
class CameraRecord:
    """How the model saw a camera, recorded in each cache file (its ``cam_K``, ``cam_centre`` and
    ``image_wh``; module docstring).

    Attributes:
        K: ``[3,3]`` the intrinsics given to the model, full-image px.
        centre: the camera head's centre the frames were made with (``intrinsics`` | ``image``).
        image_wh: the full frame's width and height, px.
    """

    K: Float[np.ndarray, "3 3"]
    centre: str
    image_wh: tuple[int, int]


def write_cache(
    root: str | os.PathLike,
    recording: Recording,
    camera: str,
    frame_index: Int[np.ndarray, " T"],
    tokens: Float[np.ndarray, "T D"],
    base: Float[np.ndarray, "T 522"],
    bbox: Float[np.ndarray, "T 4"],
    record: CameraRecord,
) -> Path:
    """Merge frames into ``root``'s cache file for (recording, camera) (atomic; finite rows only).

    ``record``: the intrinsics, camera head centre and frame size the frames were made with. A file
    made with another centre, or without the record, is an :class:`~mvbench.errors.InputError` (its
    base predictions would resolve differently)."""
    from distill.features.cached import token_path
    from distill.sam3dbody_head import CENTRES

    K, centre, image_wh = record.K, record.centre, record.image_wh

    if centre not in CENTRES:
        raise InputError(None, f"camera centre must be one of {CENTRES}, got {centre!r}")
    path = token_path(Path(root), recording, camera)
    keep = np.all(np.isfinite(tokens), 1)
    fi, tok, bas, box = (
        np.asarray(frame_index, np.int64)[keep],
        np.asarray(tokens, np.float32)[keep],
        np.asarray(base, np.float32)[keep],
        np.asarray(bbox, np.float32)[keep],
    )
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            old = str(z["cam_centre"]) if "cam_centre" in z.files else None
            if old != centre:
                raise InputError(
                    path,
                    f"this cache holds frames made with camera centre {old or 'unrecorded'}; "
                    f"the runner uses {centre!r} (write to another folder, or delete the file)",
                )
            old_fi = np.asarray(z["frame_index"])
            new = ~np.isin(old_fi, fi)
            fi = np.concatenate([old_fi[new], fi])
            tok = np.concatenate([np.asarray(z["tokens"])[new], tok])
            bas = np.concatenate([np.asarray(z["base_params"])[new], bas])
            box = np.concatenate([np.asarray(z["bbox"])[new], box])
    order = np.argsort(fi, kind="stable")
    io.save_npz(
        path,
        tokens=tok[order],
        frame_index=fi[order],
        base_params=bas[order],
        bbox=box[order],
        cam_K=np.asarray(K, np.float32),
        cam_centre=np.asarray(centre),
        image_wh=np.asarray(image_wh, np.int64),
    )
    return path


def dump(
    cohort: str | os.PathLike,
    out: str | os.PathLike,
    runner: SAM3DBodyRunner,
    reference: str = "sapiens",
    stride: int = 1,
) -> int:
    """Run ``runner`` over every recording and camera of ``cohort`` at the reference source's bboxes
    (every ``stride``-th frame) and write the cache to ``out``. Returns the frames written."""
    from mvbench.cohort import load_cohort

    feats = SAM3DBodyFeatures(runner, cache=out)
    n = 0
    for subject in load_cohort(cohort).subjects:
        for rec in subject.recordings:
            for cam in rec.session.rig().names:
                if not rec.keypoint_path(reference, cam).is_file() or not rec.video_path(cam).is_file():
                    continue
                kp = rec.load(reference, cam)
                if kp.bbox is None:
                    continue
                sel = kp.frame_index % stride == 0
                tok, _ = feats.compute(rec, cam, kp.frame_index[sel], kp.bbox[sel])
                n += int(np.all(np.isfinite(tok), 1).sum())
    return n


def factory(
    checkpoint: str, mhr_path: str = "", cache: str | None = None, device: str = "cpu"
) -> SAM3DBodyFeatures:
    """``module:distill.features.sam3dbody:factory:checkpoint=…[,mhr_path=…][,cache=…][,device=…]``."""
    return SAM3DBodyFeatures(SAM3DBodyRunner(checkpoint, mhr_path, device), cache=cache)
