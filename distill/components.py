"""Build the run's parts from a config: bodies, synthetic encoder, base head, teacher, feature source.

Shared by the trainer and the model sources so that a checkpoint and ``--model base`` rebuild
exactly the parts a run used. Rigs and the base head are cached per process (they are pure
functions of the config).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

from mvbench._digest import path_digest
from mvbench.errors import InputError

if TYPE_CHECKING:
    from distill.body import BodyRig
    from distill.body_model import BodyModel
    from distill.head import PoseHead
    from distill.sam3dbody_head import SAM3DHead
    from distill.config import Config
    from distill.features.base import FeatureSource
    from distill.features.synthetic import SyntheticEncoder
    from distill.teachers.base import Teacher


@functools.lru_cache(maxsize=4)
def student_rig(spacing_mm: float = 20.0) -> BodyRig:
    """The student's body: the procedural rig with **adult** mean proportions (the pretrained mean)."""
    from distill.rig_infant import adult_rig

    return adult_rig(spacing_mm=float(spacing_mm))


@functools.lru_cache(maxsize=4)
def truth_rig(spacing_mm: float = 20.0) -> BodyRig:
    """The body the synthetic teacher renders: the same topology with infant mean proportions."""
    from distill.rig_infant import infant_rig

    return infant_rig(spacing_mm=float(spacing_mm))


def encoder_for(cfg: Config, rig: BodyRig) -> SyntheticEncoder:
    """The synthetic frozen encoder ``[features]`` describes, for ``rig``'s parameters."""
    from distill.features.synthetic import default_encoder

    f = cfg.features
    return default_encoder(rig, f.token_dim, f.encoder_seed, f.domain_shift)


@functools.lru_cache(maxsize=4)
def _base_head(spacing_mm, token_dim, encoder_seed, domain_shift, hidden, base_seed):
    from distill.base_head import fit_base_head
    from distill.features.synthetic import default_encoder

    rig = student_rig(spacing_mm)
    return fit_base_head(
        rig, default_encoder(rig, token_dim, encoder_seed, domain_shift), hidden=hidden, seed=base_seed
    )


def _sam3dbody(ckpt: str, centre: str | None):
    return _sam3dbody_cached(ckpt, centre, path_digest(ckpt))


@functools.lru_cache(maxsize=2)
def _sam3dbody_cached(ckpt: str, centre: str | None, _digest: str):
    from distill.sam3dbody_head import load_checkpoint

    return load_checkpoint(ckpt, centre=centre)


def _mhr_body(asset: str, ckpt: str | None, centre: str | None):
    return _mhr_body_cached(asset, ckpt, centre, path_digest(asset), path_digest(ckpt) if ckpt else "")


@functools.lru_cache(maxsize=2)
def _mhr_body_cached(asset: str, ckpt: str | None, centre: str | None, _asset_digest: str, _ckpt_digest: str):
    from distill.sam3dbody import load_body_spec

    return load_body_spec(asset, _sam3dbody_cached(ckpt, centre, _ckpt_digest)[1] if ckpt else None)


def asset_digest(cfg: Config) -> str:
    """The content digests of the files the student body and head are built from (the MHR asset and
    SAM 3D Body's checkpoint; empty for the procedural body): part of a model source's fingerprint,
    so that an asset replaced at the same path invalidates cached predictions."""
    parts = [
        f"{spec}={path_digest(_target(spec, cfg))}"
        for spec in (cfg.model.body, cfg.model.head)
        if spec.startswith(("mhr:", "sam3dbody:"))
    ]
    return "|".join(parts)


def _target(spec: str, cfg: Config) -> str:
    return str(cfg.resolve(spec.split(":", 1)[1]))


def camera_centre(cfg: Config) -> str | None:
    """``[model] camera_centre`` as :func:`distill.sam3dbody_head.load_checkpoint` takes it (None for
    ``auto``: the checkpoint's ``model_config.yaml``, else ``intrinsics``)."""
    c = cfg.model.camera_centre
    return None if c == "auto" else c


def student_body(cfg: Config) -> BodyModel:
    """The student's body ``[model] body`` names (:mod:`distill.body_model`): the procedural rig
    (:func:`student_rig`) or MHR with SAM 3D Body's buffers from ``[model] head`` (cached)."""
    m = cfg.model
    if m.body == "procedural":
        return student_rig(float(cfg.data.mesh_spacing_mm))
    ckpt = _target(m.head, cfg) if m.head.startswith("sam3dbody:") else None
    return _mhr_body(_target(m.body, cfg), ckpt, camera_centre(cfg))


def base_head_for(cfg: Config) -> PoseHead | SAM3DHead:
    """The pretrained base head of a config (deterministic; cached): SAM 3D Body's own heads when
    ``[model] head = "sam3dbody:CKPT"`` (camera centre: :func:`camera_centre`), else the closed-form
    fit of :mod:`distill.base_head`."""
    if cfg.model.head.startswith("sam3dbody:"):
        return _sam3dbody(_target(cfg.model.head, cfg), camera_centre(cfg))[0]
    f = cfg.features
    return _base_head(
        float(cfg.data.mesh_spacing_mm),
        f.token_dim,
        f.encoder_seed,
        f.domain_shift,
        f.hidden,
        cfg.train.base_seed,
    )


def token_dim(cfg: Config) -> int:
    """The pose-token width the student's head takes (SAM 3D Body's decoder width, or features.token_dim)."""
    if cfg.model.head.startswith("sam3dbody:"):
        return base_head_for(cfg).token_dim
    return cfg.features.token_dim


def make_features(cfg: Config, rig: BodyModel) -> FeatureSource:
    """The feature source ``[data] features`` names."""
    spec = cfg.data.features
    if spec == "synthetic":
        from distill.features.synthetic import SyntheticFeatures

        return SyntheticFeatures(rig, encoder_for(cfg, rig))
    if spec.startswith("cached:"):
        from distill.features.cached import CachedFeatures

        return CachedFeatures(cfg.resolve(spec.split(":", 1)[1]), token_dim(cfg))
    if spec.startswith("module:"):
        from distill.features.callable import load_callable

        return load_callable(spec, token_dim(cfg))
    raise InputError(None, f"unknown feature source {spec!r}")


def make_teacher(cfg: Config) -> Teacher:
    """The teacher ``[data] teacher`` names."""
    spec = cfg.data.teacher
    if spec == "synthetic":
        from distill.teachers.synthetic import SyntheticTeacher

        return SyntheticTeacher(truth_rig(float(cfg.data.mesh_spacing_mm)), cfg.teacher, cfg.loss)
    if spec.startswith("cached:"):
        from distill.teachers.cached import CachedTeacher

        return CachedTeacher(cfg.resolve(spec.split(":", 1)[1]))
    if spec.startswith("module:"):
        from distill.teachers.callable import load_callable

        return load_callable(spec)
    raise InputError(None, f"unknown teacher {spec!r}")
