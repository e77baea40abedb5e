"""The trainer's configuration: one TOML file naming every weight and threshold of the method.

Every field has a default (the published values where the paper gives one), so a config file
only states what it changes. Unknown sections or keys, wrong types and out-of-range values are
rejected with :class:`~mvbench.errors.InputError` naming the file and the key::

    [data]
    cohort = "cohort"            # relative paths resolve against the config file's folder
    teacher = "synthetic"        # synthetic | cached:DIR | module:pkg.mod:factory
    features = "synthetic"       # synthetic | cached:DIR | module:pkg.mod:factory
    crop_hw = [64, 48]

    [optim]
    lr = 2e-5
    steps = 20000

See :func:`dump_config` for a file with every key at its value.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any

from mvbench.errors import InputError


def _f(default, lo=None, hi=None, lo_open=False, choices=None, length=None, doc=""):
    """A config field with its validation rule (range, choices, list length)."""
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, choices=choices, length=length, doc=doc)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass
class DataConfig:
    """Where the training frames, their teacher labels and their pose tokens come from."""

    cohort: str = _f("", doc="cohort directory (sessions with role = 'train' are used; 'heldout' never)")
    teacher: str = _f("synthetic", doc="synthetic | cached:DIR | module:pkg.mod:factory")
    features: str = _f("synthetic", doc="synthetic | cached:DIR | module:pkg.mod:factory")
    reference_source: str = _f("sapiens", doc="keypoint source whose bbox defines the crop")
    crop_hw: list = _f([64, 48], lo=8, length=2, doc="crop height, width in px (aspect W/H 0.75)")
    roles: list = _f(["train"], doc="session roles used for training (sessions without a role count as train)")
    mesh_spacing_mm: float = _f(20.0, lo=5.0, doc="vertex spacing of the procedural rig mesh (coarser = faster)")


@dataclasses.dataclass
class LoaderConfig:
    """The online loader (method: interleaved recordings, strided short runs, per-recording cap) and
    its augmentation: crop-scale/shift jitter and photometric jitter of the features' input (which
    sources can have which: :mod:`distill.augment`)."""

    stride: int = _f(10, lo=1, doc="sample every stride-th frame (frame_index % stride == 0)")
    run_length: int = _f(4, lo=1, doc="temporally adjacent sampled frames per run")
    recording_cap: int = _f(64, lo=1, doc="frames a recording may contribute before it is set aside")
    interleave: int = _f(8, lo=1, doc="recordings open at once (consecutive samples rotate through them)")
    val_fraction: float = _f(0.1, lo=0.0, hi=0.9, doc="fraction of training subjects held out for validation (at least one)")
    crop_scale_jitter: float = _f(0.1, lo=0.0, hi=0.5, doc="bbox scale factor drawn from exp(U(-j, j))")
    crop_shift_jitter: float = _f(0.05, lo=0.0, hi=0.5, doc="bbox centre shift, fraction of its size")
    brightness_jitter: float = _f(0.1, lo=0.0, hi=1.0, doc="photometric: additive brightness U(-j, j) (image in [0, 1])")
    contrast_jitter: float = _f(0.2, lo=0.0, hi=1.0, doc="photometric: contrast gain exp(U(-j, j))")
    colour_jitter: float = _f(0.1, lo=0.0, hi=1.0, doc="photometric: per-channel gain exp(U(-j, j))")
    blur_max_px: float = _f(1.0, lo=0.0, hi=10.0, doc="photometric: Gaussian blur sigma U(0, b) crop px")
    max_rejections: int = _f(1000, lo=1, doc="consecutive gate rejections before the loader gives up")


@dataclasses.dataclass
class GateConfig:
    """Frame acceptance (method: detection > 0.5, mask ≥ 5000 px, off the edge; then mask vs teacher
    segmentation IoU > 0.35 or ≥ 70 % of the mask inside it). Names = :mod:`distill.gating` kwargs."""

    min_score: float = _f(0.5, lo=0.0, hi=1.0, doc="detection score must exceed this")
    min_mask_px: int = _f(5000, lo=0, doc="infant mask area in full-image pixels")
    edge_margin_px: int = _f(1, lo=0, doc="a mask within this many px of the frame edge touches it")
    min_iou: float = _f(0.35, lo=0.0, hi=1.0)
    min_inside: float = _f(0.7, lo=0.0, hi=1.0)


@dataclasses.dataclass
class LossConfig:
    """Objective weights, keypoint sub-weights, confidence gate and excluded segmentation classes.

    Names follow :class:`distill.losses.LossConfig`; ``face_neck_classes + hair_classes`` become its
    ``exclude_classes`` (DESIGN §5: the ids differ between Sapiens 1 and 2, so they are config).
    """

    w_kpt: float = _f(0.5, lo=0.0, doc="weight of the body keypoint group (all 70 body and hand keypoints)")
    w_normal: float = _f(0.5, lo=0.0)
    w_depth: float = _f(0.5, lo=0.0)
    w_silh: float = _f(0.1, lo=0.0)
    lambda_ss: float = _f(0.0, lo=0.0, doc="L2 prior on shape and scale (its rows train only with train.train_shape_scale)")
    conf_gate: float = _f(0.3, lo=0.0, hi=1.0, doc="teacher keypoints below this confidence are dropped")
    kpt_w_major12: float = _f(1.0, lo=0.0, doc="weight of the 12 major joints' term")
    kpt_w_head5: float = _f(1.0, lo=0.0, doc="weight of the 5 head anchors' term")
    kpt_w_face: float = _f(0.1, lo=0.0, doc="weight of the 238 dense face landmarks' term")
    kpt_robust: str = _f("huber", choices=["geman_mcclure", "huber"])
    kpt_scale_px: float = _f(4.0, lo=0.0, lo_open=True,
                             doc="robust keypoint kernel scale δ in full-image px (Huber/δ ≈ r/δ beyond δ)")
    normal_erode_px: int = _f(2, lo=0, doc="erosion of the body mask for the normal term, px")
    depth_scale_mm: float = _f(100.0, lo=0.0, lo_open=True, doc="depth residual unit, mm")
    depth_cap: float = _f(1.0, lo=0.0, lo_open=True,
                          doc="per-pixel depth cost cap (in depth_scale_mm units) = cost of an uncovered mask pixel")
    silh_sigma_px: float = _f(2.0, lo=0.0, lo_open=True)
    face_neck_classes: list = _f([3], doc="segmentation ids of face/neck (Sapiens 2: 3; Sapiens 1: 2)")
    hair_classes: list = _f([4], doc="segmentation ids of hair (Sapiens 2: 4; Sapiens 1: 3)")
    normal_transform: list = _f([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], length=3,
                                doc="camera-frame normals → teacher convention (3×3 rows)")
    render_patch: int = _f(16, lo=1, doc="rasterizer patch size, px")
    vis_tol_mm: float = _f(15.0, lo=0.0)
    lens: bool = _f(True, doc="project through the full camera's lens distortion (false: pinhole crop camera)")


@dataclasses.dataclass
class OptimConfig:
    """Adam with global-norm clipping, linear warmup then constant."""

    lr: float = _f(2e-5, lo=0.0, lo_open=True)
    warmup_steps: int = _f(500, lo=0)
    steps: int = _f(20000, lo=1)
    batch_size: int = _f(2, lo=1, doc="global micro-batch (split over devices)")
    accumulation: int = _f(1, lo=1, doc="micro-batches per optimiser update")
    clip_norm: float = _f(1.0, lo=0.0, lo_open=True)
    b1: float = _f(0.9, lo=0.0, hi=1.0)
    b2: float = _f(0.999, lo=0.0, hi=1.0)


@dataclasses.dataclass
class TrainConfig:
    """Loop bookkeeping: seeds, what trains, how often to validate, log and checkpoint."""

    seed: int = _f(0, lo=0)
    train_shape_scale: bool = _f(False, doc="train the shape/scale readout rows under lambda_ss")
    val_every: int = _f(100, lo=1)
    val_batches: int = _f(2, lo=1)
    log_every: int = _f(10, lo=1)
    ckpt_every: int = _f(500, lo=1)
    keep_checkpoints: int = _f(3, lo=1)
    base_seed: int = _f(0, lo=0, doc="seed of the pretrained base head")
    progress: bool = _f(True)


@dataclasses.dataclass
class FeatureConfig:
    """The synthetic frozen encoder (ignored by cached / callable feature sources)."""

    token_dim: int = _f(256, lo=8)
    encoder_seed: int = _f(1234, lo=0)
    domain_shift: float = _f(0.1, lo=0.0, doc="size of the infant-vs-adult appearance shift in token space")
    hidden: int = _f(512, lo=8, doc="hidden width of the pose head")


@dataclasses.dataclass
class TeacherConfig:
    """Failure modes of the synthetic teacher (ignored by cached / callable teachers)."""

    seed: int = _f(7, lo=0)
    kpt_noise_px: float = _f(1.5, lo=0.0, doc="2D noise in full-image px")
    caregiver_hand_rate: float = _f(0.05, lo=0.0, hi=1.0, doc="frames with keypoints on a caregiver's hand")
    blanket_rate: float = _f(0.05, lo=0.0, hi=1.0, doc="frames with keypoints on a blanket")
    low_conf_limb_rate: float = _f(0.1, lo=0.0, hi=1.0, doc="frames with one limb at low confidence")
    depth_scale_range: list = _f([0.5, 2.0], length=2, doc="relative depth = a·z + b, a drawn from this range")
    low_det_rate: float = _f(0.03, lo=0.0, hi=1.0, doc="frames whose detection score falls below the gate")
    wrong_mask_rate: float = _f(0.03, lo=0.0, hi=1.0, doc="frames whose detector mask misses the infant")


@dataclasses.dataclass
class ModelConfig:
    """The student: its body model and the head it starts from (:mod:`distill.body_model`)."""

    body: str = _f("procedural", doc="procedural | mhr:ASSET_NPZ_OR_DIR (a converted MHR asset, `mvbench distill convert-mhr`)")
    head: str = _f("fitted", doc="fitted (the closed-form base head of distill.base_head) | sam3dbody:CKPT "
                                 "(SAM 3D Body's MHRHead.proj + camera head; needs body = mhr:…)")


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


@dataclasses.dataclass
class Config:
    """The whole trainer configuration (one attribute per TOML section)."""

    model: ModelConfig = dataclasses.field(default_factory=ModelConfig)
    data: DataConfig = dataclasses.field(default_factory=DataConfig)
    loader: LoaderConfig = dataclasses.field(default_factory=LoaderConfig)
    gate: GateConfig = dataclasses.field(default_factory=GateConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    optim: OptimConfig = dataclasses.field(default_factory=OptimConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    features: FeatureConfig = dataclasses.field(default_factory=FeatureConfig)
    teacher: TeacherConfig = dataclasses.field(default_factory=TeacherConfig)
    base_dir: str = ""  # folder relative paths resolve against (not a TOML key)

    def resolve(self, p: str) -> Path:
        """A path from the config, relative to the config file's folder."""
        path = Path(os.path.expanduser(p))
        return path if path.is_absolute() or not self.base_dir else Path(self.base_dir) / path

    def absolute(self) -> "Config":
        """A copy whose cohort and ``cached:DIR`` paths are absolute (what a checkpoint stores)."""
        d = self.to_dict()
        if d["data"]["cohort"]:
            d["data"]["cohort"] = str(self.resolve(d["data"]["cohort"]).resolve())
        for key in ("teacher", "features"):
            spec = d["data"][key]
            if spec.startswith("cached:"):
                d["data"][key] = "cached:" + str(self.resolve(spec.split(":", 1)[1]).resolve())
        for key, kind in (("body", "mhr"), ("head", "sam3dbody")):
            spec = d["model"][key]
            if spec.startswith(kind + ":"):
                d["model"][key] = kind + ":" + str(self.resolve(spec.split(":", 1)[1]).resolve())
        return config_from_dict(d, path=None, base_dir=self.base_dir)

    def to_dict(self) -> dict:
        return {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}

    def replace(self, **sections) -> "Config":
        """A copy with some fields changed, e.g. ``cfg.replace(optim={"steps": 10})``."""
        d = self.to_dict()
        for sec, vals in sections.items():
            d[sec].update(vals)
        return config_from_dict(d, path=None, base_dir=self.base_dir)


def _check_value(value: Any, default: Any, fld: dataclasses.Field, key: str, path) -> Any:
    m = fld.metadata
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(path, f"{key} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(path, f"{key} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(path, f"{key} must be a finite number, got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(path, f"{key} must be a string, got {value!r}")
    elif isinstance(default, list):
        if not isinstance(value, list):
            raise InputError(path, f"{key} must be a list, got {value!r}")
        if m["length"] is not None and len(value) != m["length"]:
            raise InputError(path, f"{key} must have {m['length']} entries, got {len(value)}")
        want = type(default[0]) if default else None
        if want is list:
            if any(not isinstance(r, list) or len(r) != len(default[0]) or
                   any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in r) for r in value):
                raise InputError(path, f"{key} must be {len(default)} rows of {len(default[0])} numbers")
            return [[float(x) for x in r] for r in value]
        for v in value:
            is_num = isinstance(v, (int, float)) and not isinstance(v, bool)
            ok = {float: is_num, int: is_num and isinstance(v, int), str: isinstance(v, str), None: True}[want]
            if not ok:
                raise InputError(path, f"{key} entries must be {want.__name__}, got {v!r}")
        value = [float(v) for v in value] if want is float else list(value)
    nums = value if isinstance(value, list) else [value]
    for v in nums:
        if not isinstance(v, (int, float)):
            continue
        if m["lo"] is not None and (v < m["lo"] or (m["lo_open"] and v == m["lo"])):
            raise InputError(path, f"{key} must be {'>' if m['lo_open'] else '≥'} {m['lo']}, got {v!r}")
        if m["hi"] is not None and v > m["hi"]:
            raise InputError(path, f"{key} must be ≤ {m['hi']}, got {v!r}")
    if m["choices"] is not None and value not in m["choices"]:
        raise InputError(path, f"{key} must be one of {m['choices']}, got {value!r}")
    return value


def config_from_dict(data: dict, path: str | os.PathLike | None = None, base_dir: str = "") -> Config:
    """Build and validate a :class:`Config` from a nested dict (as read from TOML).

    Raises:
        InputError: naming ``path`` and the offending ``section.key``.
    """
    if not isinstance(data, dict):
        raise InputError(path, "config must be a table of sections")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise InputError(path, f"unknown section [{unknown[0]}] (known: {', '.join(SECTIONS)})")
    sections = {}
    for name, cls in SECTIONS.items():
        raw = data.get(name, {})
        if not isinstance(raw, dict):
            raise InputError(path, f"[{name}] must be a table")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        bad = sorted(set(raw) - set(fields))
        if bad:
            raise InputError(path, f"unknown key {name}.{bad[0]} (known in [{name}]: {', '.join(fields)})")
        defaults = cls()
        vals = {k: _check_value(v, getattr(defaults, k), fields[k], f"{name}.{k}", path) for k, v in raw.items()}
        sections[name] = cls(**vals)
    cfg = Config(**sections, base_dir=base_dir)
    _check_cross(cfg, path)
    return cfg


def _check_cross(cfg: Config, path) -> None:
    for key in ("teacher", "features"):
        spec = getattr(cfg.data, key)
        kind = spec.split(":", 1)[0]
        if kind not in ("synthetic", "cached", "module"):
            raise InputError(path, f"data.{key} must be 'synthetic', 'cached:DIR' or 'module:pkg.mod:factory', got {spec!r}")
        if kind in ("cached", "module") and ":" not in spec:
            raise InputError(path, f"data.{key} = {spec!r} needs a target after ':'")
    m = cfg.model
    if m.body != "procedural" and not (m.body.startswith("mhr:") and len(m.body) > 4):
        raise InputError(path, f"model.body must be 'procedural' or 'mhr:ASSET_NPZ_OR_DIR', got {m.body!r}")
    if m.head != "fitted" and not (m.head.startswith("sam3dbody:") and len(m.head) > 10):
        raise InputError(path, f"model.head must be 'fitted' or 'sam3dbody:CKPT', got {m.head!r}")
    if (m.body == "procedural") != (m.head == "fitted"):
        raise InputError(path, "model.body = 'mhr:…' goes with model.head = 'sam3dbody:CKPT' (SAM 3D Body's head drives "
                               "MHR), and the procedural body with the fitted head")
    if m.body != "procedural" and cfg.data.features == "synthetic":
        raise InputError(path, "data.features = 'synthetic' encodes procedural-rig parameters; with model.body = "
                               "'mhr:…' use cached:DIR or module:… pose tokens (e.g. distill.features.sam3dbody)")
    lo, hi = cfg.teacher.depth_scale_range
    if not 0 < lo <= hi:
        raise InputError(path, f"teacher.depth_scale_range must be 0 < low ≤ high, got {[lo, hi]}")
    for key in ("face_neck_classes", "hair_classes"):
        if any(not isinstance(c, int) or c < 0 for c in getattr(cfg.loss, key)):
            raise InputError(path, f"loss.{key} must be non-negative integer class ids")
    if cfg.optim.warmup_steps > cfg.optim.steps:
        raise InputError(path, f"optim.warmup_steps ({cfg.optim.warmup_steps}) exceeds optim.steps ({cfg.optim.steps})")


def load_config(path: str | os.PathLike) -> Config:
    """Read a trainer config TOML; relative paths in it resolve against its folder.

    Raises:
        InputError: missing or unparsable file, unknown section/key, wrong type or range.
    """
    from mvbench.io import read_toml

    path = Path(path)
    data = read_toml(path, "config file")
    return config_from_dict(data, path=path, base_dir=str(path.parent.resolve()))


def dump_config(cfg: Config) -> str:
    """The config as TOML text with every key (what a checkpoint stores)."""
    import tomli_w

    return tomli_w.dumps(cfg.to_dict())


#: keys earlier versions wrote and this one no longer has (a checkpoint's stored config may hold them)
REMOVED_KEYS = {"loader": ("photometric_jitter",), "loss": ("kpt_w_body",)}


def config_from_text(text: str, base_dir: str = "") -> Config:
    """Parse TOML text written by :func:`dump_config` (e.g. from a checkpoint); keys of
    :data:`REMOVED_KEYS` are dropped, so older checkpoints stay readable."""
    from mvbench.io import parse_toml

    data = parse_toml(text)
    for sec, keys in REMOVED_KEYS.items():
        for k in keys:
            if isinstance(data.get(sec), dict):
                data[sec].pop(k, None)
    return config_from_dict(data, path=None, base_dir=base_dir)


def core_loss_config(cfg: Config):
    """The :class:`distill.losses.LossConfig` this config names (imports jax lazily)."""
    from distill import losses

    d = dataclasses.asdict(cfg.loss)
    d["exclude_classes"] = tuple(sorted(set(d.pop("face_neck_classes")) | set(d.pop("hair_classes"))))
    d["normal_transform"] = tuple(tuple(r) for r in d["normal_transform"])
    known = {f.name for f in dataclasses.fields(losses.LossConfig)}
    return losses.LossConfig(**{k: v for k, v in d.items() if k in known})


def demo_config(cohort: str | os.PathLike, **sections) -> Config:
    """The small CPU demo run (≈ 2–3 min on 2 cores): the published objective, 48×36 crops, a coarse
    mesh, 300 updates at a larger learning rate than the paper's 2e-5 (which is meant for ~20k
    updates). ``sections`` override fields, e.g. ``optim={"steps": 50}``."""
    cfg = Config().replace(
        data={"cohort": str(cohort), "crop_hw": [48, 36], "mesh_spacing_mm": 30.0},
        loader={"recording_cap": 40, "interleave": 4},
        # the published objective (LossConfig defaults: weights 0.5/0.5/0.5/0.1, keypoint groups
        # 1.0/1.0/0.5/0.1, Huber at 4 image px); only the rasterizer patch shrinks with the crop
        loss={"render_patch": 8},
        optim={"lr": 1e-4, "warmup_steps": 10, "steps": 300, "batch_size": 4},
        features={"token_dim": 256, "hidden": 512},
        train={"val_every": 50, "val_batches": 2, "log_every": 10, "ckpt_every": 100, "progress": True},
    )
    return cfg.replace(**sections) if sections else cfg
