"""The sections of the trainer's configuration, one type each, validated by pydantic.

Each section is a frozen pydantic dataclass: its fields carry their type, default, range and
documentation, so constructing one (from a TOML table or in code) checks every value, and a frozen
section is hashable (``LossConfig`` is a static argument of the jitted training step). Types are
strict (``true`` is not ``1``, ``2.5`` is not an integer, ``"1.0"`` is not a number; an integer is
accepted for a float), numbers must be finite, and unknown keys are refused. Lists in TOML become
tuples. :mod:`distill.config` assembles the sections and turns a validation error into a one-line
:class:`~mvbench.errors.InputError` naming the file and ``section.key``.
"""

from __future__ import annotations

from typing import Annotated, Literal

import pydantic
from pydantic import Field, Strict, StrictBool, StrictInt, StrictStr

#: pydantic settings shared by every section
SECTION = pydantic.ConfigDict(extra="forbid", allow_inf_nan=False)

Number = Annotated[float, Strict()]  # an int is still accepted (TOML ``1`` for ``1.0``); a bool or str is not
ClassId = Annotated[int, Strict(), Field(ge=0)]
Row3 = tuple[Number, Number, Number]
_SPEC = r"^(synthetic|cached:.+|module:.+)$"


def _section(cls):
    return pydantic.dataclasses.dataclass(frozen=True, config=SECTION)(cls)


@_section
class DataConfig:
    """Where the training frames, their teacher labels and their pose tokens come from."""

    cohort: StrictStr = Field(
        "", description="cohort directory (sessions with role = 'train' are used; 'heldout' never)"
    )
    teacher: StrictStr = Field(
        "synthetic", pattern=_SPEC, description="synthetic | cached:DIR | module:pkg.mod:factory"
    )
    features: StrictStr = Field(
        "synthetic", pattern=_SPEC, description="synthetic | cached:DIR | module:pkg.mod:factory"
    )
    reference_source: StrictStr = Field("sapiens", description="keypoint source whose bbox defines the crop")
    crop_hw: tuple[Annotated[int, Strict(), Field(ge=8)], Annotated[int, Strict(), Field(ge=8)]] = Field(
        (64, 48), description="crop height, width in px (aspect W/H 0.75)"
    )
    roles: tuple[StrictStr, ...] = Field(
        ("train",), description="session roles used for training (sessions without a role count as train)"
    )
    mesh_spacing_mm: Number = Field(
        20.0, ge=5.0, description="vertex spacing of the procedural rig mesh (coarser = faster)"
    )


@_section
class LoaderConfig:
    """The online loader (method: interleaved recordings, strided short runs, per-recording cap) and
    its augmentation: crop-scale/shift jitter and photometric jitter of the features' input (which
    sources can have which: :mod:`distill.augment`)."""

    stride: StrictInt = Field(
        10, ge=1, description="sample every stride-th frame (frame_index % stride == 0)"
    )
    run_length: StrictInt = Field(4, ge=1, description="temporally adjacent sampled frames per run")
    recording_cap: StrictInt = Field(
        64, ge=1, description="frames a recording may contribute before it is set aside"
    )
    interleave: StrictInt = Field(
        8, ge=1, description="recordings open at once (consecutive samples rotate through them)"
    )
    val_fraction: Number = Field(
        0.1,
        ge=0.0,
        le=0.9,
        description="fraction of training subjects held out for validation (at least one)",
    )
    crop_scale_jitter: Number = Field(
        0.1, ge=0.0, le=0.5, description="bbox scale factor drawn from exp(U(-j, j))"
    )
    crop_shift_jitter: Number = Field(
        0.05, ge=0.0, le=0.5, description="bbox centre shift, fraction of its size"
    )
    brightness_jitter: Number = Field(
        0.1, ge=0.0, le=1.0, description="photometric: additive brightness U(-j, j) (image in [0, 1])"
    )
    contrast_jitter: Number = Field(
        0.2, ge=0.0, le=1.0, description="photometric: contrast gain exp(U(-j, j))"
    )
    colour_jitter: Number = Field(
        0.1, ge=0.0, le=1.0, description="photometric: per-channel gain exp(U(-j, j))"
    )
    blur_max_px: Number = Field(
        1.0, ge=0.0, le=10.0, description="photometric: Gaussian blur sigma U(0, b) crop px"
    )
    max_rejections: StrictInt = Field(
        1000, ge=1, description="consecutive gate rejections before the loader gives up"
    )


@_section
class GateConfig:
    """Frame acceptance (method: detection > 0.5, mask ≥ 5000 px, off the edge; then mask vs teacher
    segmentation IoU > 0.35 or ≥ 70 % of the mask inside it). Names = :mod:`distill.gating` kwargs."""

    min_score: Number = Field(0.5, ge=0.0, le=1.0, description="detection score must exceed this")
    min_mask_px: StrictInt = Field(5000, ge=0, description="infant mask area in full-image pixels")
    edge_margin_px: StrictInt = Field(
        1, ge=0, description="a mask within this many px of the frame edge touches it"
    )
    min_iou: Number = Field(0.35, ge=0.0, le=1.0)
    min_inside: Number = Field(0.7, ge=0.0, le=1.0)


@_section
class LossConfig:
    """Every weight, sub-weight, gate and class id of the losses (:mod:`distill.losses`), as the
    trainer's ``[loss]`` section and as the static argument of the training step.

    The excluded segmentation classes are ``face_neck_classes + hair_classes`` (the ids differ
    between Sapiens 1 and 2 — Sapiens 2: Face_Neck 3, Hair 4; Sapiens 1: 2, 3 — so they are
    config): :attr:`exclude_classes`.
    """

    w_kpt: Number = Field(
        0.5, ge=0.0, description="weight of the body keypoint group (all 70 body and hand keypoints)"
    )
    w_normal: Number = Field(0.5, ge=0.0)
    w_depth: Number = Field(0.5, ge=0.0)
    w_silh: Number = Field(0.1, ge=0.0)
    lambda_ss: Number = Field(
        0.0,
        ge=0.0,
        description="L2 prior on shape and scale (its rows train only with train.train_shape_scale)",
    )
    conf_gate: Number = Field(
        0.3, ge=0.0, le=1.0, description="teacher keypoints below this confidence are dropped"
    )
    kpt_w_major12: Number = Field(1.0, ge=0.0, description="weight of the 12 major joints' term")
    kpt_w_head5: Number = Field(1.0, ge=0.0, description="weight of the 5 head anchors' term")
    kpt_w_face: Number = Field(0.1, ge=0.0, description="weight of the 238 dense face landmarks' term")
    kpt_robust: Literal["geman_mcclure", "huber"] = "huber"
    kpt_scale_px: Number = Field(
        4.0, gt=0.0, description="robust keypoint kernel scale δ in full-image px (Huber/δ ≈ r/δ beyond δ)"
    )
    normal_erode_px: StrictInt = Field(
        2, ge=0, description="erosion of the body mask for the normal term, px"
    )
    depth_scale_mm: Number = Field(100.0, gt=0.0, description="depth residual unit, mm")
    depth_cap: Number = Field(
        1.0,
        gt=0.0,
        description="per-pixel depth cost cap (in depth_scale_mm units) = cost of an uncovered mask pixel",
    )
    silh_sigma_px: Number = Field(2.0, gt=0.0)
    face_neck_classes: tuple[ClassId, ...] = Field(
        (3,), description="segmentation ids of face/neck (Sapiens 2: 3; Sapiens 1: 2)"
    )
    hair_classes: tuple[ClassId, ...] = Field(
        (4,), description="segmentation ids of hair (Sapiens 2: 4; Sapiens 1: 3)"
    )
    normal_transform: tuple[Row3, Row3, Row3] = Field(
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        description="camera-frame normals → teacher convention (3×3 rows)",
    )
    render_patch: StrictInt = Field(16, ge=1, description="rasterizer patch size, px")
    vis_tol_mm: Number = Field(15.0, ge=0.0)
    lens: StrictBool = Field(
        True, description="project through the full camera's lens distortion (false: pinhole crop camera)"
    )

    @property
    def exclude_classes(self) -> tuple[int, ...]:
        """Segmentation classes left out of the dense terms: face/neck and hair, sorted."""
        return tuple(sorted(set(self.face_neck_classes) | set(self.hair_classes)))


@_section
class OptimConfig:
    """Adam with global-norm clipping, linear warmup then constant."""

    lr: Number = Field(2e-5, gt=0.0)
    warmup_steps: StrictInt = Field(500, ge=0)
    steps: StrictInt = Field(20000, ge=1)
    batch_size: StrictInt = Field(2, ge=1, description="global micro-batch (split over devices)")
    accumulation: StrictInt = Field(1, ge=1, description="micro-batches per optimiser update")
    clip_norm: Number = Field(1.0, gt=0.0)
    b1: Number = Field(0.9, ge=0.0, le=1.0)
    b2: Number = Field(0.999, ge=0.0, le=1.0)

    @pydantic.model_validator(mode="after")
    def _warmup_within_steps(self):
        if self.warmup_steps > self.steps:
            raise ValueError(f"optim.warmup_steps ({self.warmup_steps}) exceeds optim.steps ({self.steps})")
        return self


@_section
class TrainConfig:
    """Loop bookkeeping: seeds, what trains, how often to validate, log and checkpoint."""

    seed: StrictInt = Field(0, ge=0)
    train_shape_scale: StrictBool = Field(
        False, description="train the shape/scale readout rows under lambda_ss"
    )
    val_every: StrictInt = Field(100, ge=1)
    val_batches: StrictInt = Field(2, ge=1)
    log_every: StrictInt = Field(10, ge=1)
    ckpt_every: StrictInt = Field(500, ge=1)
    keep_checkpoints: StrictInt = Field(3, ge=1)
    base_seed: StrictInt = Field(0, ge=0, description="seed of the pretrained base head")
    progress: StrictBool = True


@_section
class FeatureConfig:
    """The synthetic frozen encoder (ignored by cached / callable feature sources)."""

    token_dim: StrictInt = Field(256, ge=8)
    encoder_seed: StrictInt = Field(1234, ge=0)
    domain_shift: Number = Field(
        0.1, ge=0.0, description="size of the infant-vs-adult appearance shift in token space"
    )
    hidden: StrictInt = Field(512, ge=8, description="hidden width of the pose head")


@_section
class TeacherConfig:
    """Failure modes of the synthetic teacher (ignored by cached / callable teachers)."""

    seed: StrictInt = Field(7, ge=0)
    kpt_noise_px: Number = Field(1.5, ge=0.0, description="2D noise in full-image px")
    caregiver_hand_rate: Number = Field(
        0.05, ge=0.0, le=1.0, description="frames with keypoints on a caregiver's hand"
    )
    blanket_rate: Number = Field(0.05, ge=0.0, le=1.0, description="frames with keypoints on a blanket")
    low_conf_limb_rate: Number = Field(
        0.1, ge=0.0, le=1.0, description="frames with one limb at low confidence"
    )
    depth_scale_range: tuple[Number, Number] = Field(
        (0.5, 2.0), description="relative depth = a·z + b, a drawn from this range"
    )
    low_det_rate: Number = Field(
        0.03, ge=0.0, le=1.0, description="frames whose detection score falls below the gate"
    )
    wrong_mask_rate: Number = Field(
        0.03, ge=0.0, le=1.0, description="frames whose detector mask misses the infant"
    )

    @pydantic.model_validator(mode="after")
    def _depth_range_ordered(self):
        lo, hi = self.depth_scale_range
        if not 0 < lo <= hi:
            raise ValueError(f"teacher.depth_scale_range must be 0 < low ≤ high, got {[lo, hi]}")
        return self


@_section
class ModelConfig:
    """The student: its body model and the head it starts from (:mod:`distill.body_model`)."""

    body: StrictStr = Field(
        "procedural",
        pattern=r"^(procedural|mhr:.+)$",
        description="procedural | mhr:ASSET_NPZ_OR_DIR (a converted MHR asset, `mvbench distill convert-mhr`)",
    )
    head: StrictStr = Field(
        "fitted",
        pattern=r"^(fitted|sam3dbody:.+)$",
        description="fitted (the closed-form base head of distill.base_head) | sam3dbody:CKPT "
        "(SAM 3D Body's MHRHead.proj + camera head; needs body = mhr:…)",
    )
    camera_centre: Literal["auto", "intrinsics", "image"] = Field(
        "auto",
        description="the SAM 3D Body camera head's centre (distill.sam3dbody_head): auto (what the "
        "checkpoint's model_config.yaml sets, else intrinsics) | intrinsics | image",
    )


#: TOML section name → its type, in file order
SECTIONS = {
    "model": ModelConfig,
    "data": DataConfig,
    "loader": LoaderConfig,
    "gate": GateConfig,
    "loss": LossConfig,
    "optim": OptimConfig,
    "train": TrainConfig,
    "features": FeatureConfig,
    "teacher": TeacherConfig,
}
