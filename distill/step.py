"""The jit-compiled training and evaluation steps (pure functions of head, optimiser state, batch).

* optimiser: Adam (no weight decay) after global-norm clipping, learning rate warmed up linearly
  to its peak and then held constant; shape/scale readout rows frozen by
  :func:`distill.head.masked_optimizer` unless ``train_shape_scale``;
* gradient accumulation: a step takes ``[A, B, ...]`` micro-batches, ``lax.scan`` sums their
  gradients, and applies one update with the mean (effective batch ``A·B``);
* data parallel: with more than one local device the micro-batch axis ``B`` is sharded over a
  1-D mesh (``data``) and head/optimiser state are replicated; XLA inserts the gradient all-reduce.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, PyTree

from distill.config import Config
from distill.config_sections import LossConfig
from distill.losses import TeacherLabels

LABEL_FIELDS = TeacherLabels._fields  # keypoints, depth, normals, segmentation, mask, det_score
#: a batch's arrays: the token, the crop camera (``K``; ``K_full``, ``dist`` of the full camera), the
#: full image's centre in crop px (``image_centre [2]``, for SAM 3D Body's ``image`` camera centre)
#: and the teacher's labels
BATCH_KEYS = ("tokens", "K", "K_full", "dist", "image_centre") + LABEL_FIELDS


def lr_schedule(peak: float, warmup_steps: int) -> optax.Schedule:
    """Linear warmup from 0 to ``peak`` over ``warmup_steps`` updates, then constant."""
    if warmup_steps <= 0:
        return optax.constant_schedule(peak)
    return optax.join_schedules(
        [optax.linear_schedule(0.0, peak, warmup_steps), optax.constant_schedule(peak)], [warmup_steps]
    )


def make_optimizer(cfg: Config, head: PyTree) -> optax.GradientTransformation:
    """Clip → Adam(warmup→constant), with the shape/scale rows masked unless ``train_shape_scale``."""
    from distill.head import masked_optimizer

    o = cfg.optim
    inner = optax.chain(
        optax.clip_by_global_norm(o.clip_norm),
        optax.adam(lr_schedule(o.lr, o.warmup_steps), b1=o.b1, b2=o.b2),
    )
    return masked_optimizer(inner, head, cfg.train.train_shape_scale)


def batch_loss(
    head: PyTree, rig: PyTree, batch: dict[str, Array], loss_cfg: LossConfig
) -> tuple[Float[Array, ""], dict[str, Float[Array, ""]]]:
    """Mean over the batch (:data:`BATCH_KEYS`, a leading batch axis) of every loss term; returns
    ``(total, terms)``."""
    from distill.losses import compute_losses

    params = jax.vmap(head)(batch["tokens"])
    if hasattr(head, "resolve_camera"):  # SAM 3D Body's camera head: (s, tx, ty) → translation for the crop
        hw = batch["mask"].shape[-2:]
        params = jax.vmap(lambda p, K, c: head.resolve_camera(p, K, hw, image_centre=c))(
            params, batch["K"], batch["image_centre"]
        )
    labels = TeacherLabels(*(batch[k] for k in LABEL_FIELDS))
    terms = jax.vmap(lambda p, K, Kf, d, lab: compute_losses(rig, p, K, lab, loss_cfg, lens=(Kf, d)))(
        params, batch["K"], batch["K_full"], batch["dist"], labels
    )
    terms = {k: jnp.mean(v) for k, v in terms.items()}
    return terms["total"], terms


def make_train_step(loss_cfg: LossConfig, optimizer: optax.GradientTransformation) -> Callable[..., tuple]:
    """``step(head, opt_state, rig, batch[A, B, ...]) -> (head, opt_state, terms)`` (jit-compiled)."""
    grad_fn = jax.value_and_grad(lambda h, r, b: batch_loss(h, r, b, loss_cfg), has_aux=True)

    def step(head, opt_state, rig, batch):
        def micro(carry, mb):
            g_acc, t_acc = carry
            (_, terms), g = grad_fn(head, rig, mb)
            return (
                jax.tree_util.tree_map(jnp.add, g_acc, g),
                jax.tree_util.tree_map(jnp.add, t_acc, terms),
            ), None

        first = jax.tree_util.tree_map(lambda x: x[0], batch)
        t_shape = jax.eval_shape(lambda h, r, b: batch_loss(h, r, b, loss_cfg)[1], head, rig, first)
        zeros = (
            jax.tree_util.tree_map(jnp.zeros_like, head),
            jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), t_shape),
        )
        (g, t), _ = jax.lax.scan(micro, zeros, batch)
        n = batch["tokens"].shape[0]
        g = jax.tree_util.tree_map(lambda x: x / n, g)
        t = jax.tree_util.tree_map(lambda x: x / n, t)
        updates, opt_state = optimizer.update(g, opt_state, head)
        return optax.apply_updates(head, updates), opt_state, t

    return jax.jit(step)


def make_eval_step(loss_cfg: LossConfig) -> Callable[..., dict[str, Float[Array, ""]]]:
    """``evaluate(head, rig, batch[B, ...]) -> terms`` (jit-compiled)."""
    return jax.jit(lambda head, rig, batch: batch_loss(head, rig, batch, loss_cfg)[1])


class Placement:
    """Where arrays live: one device, or a 1-D ``data`` mesh over all local devices."""

    def __init__(self, devices: Sequence[jax.Device] | None = None):
        self.devices = list(devices if devices is not None else jax.local_devices())
        self.n = len(self.devices)
        if self.n > 1:
            from jax.sharding import Mesh, NamedSharding, PartitionSpec

            mesh = Mesh(np.array(self.devices), ("data",))
            self.replicated = NamedSharding(mesh, PartitionSpec())
            self.micro = NamedSharding(mesh, PartitionSpec(None, "data"))  # [A, B, ...]: shard B
            self.flat = NamedSharding(mesh, PartitionSpec("data"))  # [B, ...]

    def replicate(self, tree: PyTree) -> PyTree:
        return tree if self.n == 1 else jax.device_put(tree, self.replicated)

    def batch(self, arrays: dict[str, np.ndarray], accumulated: bool = True) -> dict[str, Array]:
        arrays = {k: jnp.asarray(arrays[k]) for k in BATCH_KEYS}
        if self.n == 1:
            return arrays
        return jax.device_put(arrays, self.micro if accumulated else self.flat)
