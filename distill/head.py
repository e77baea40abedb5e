"""The pose head: pose token → body parameters, with maskable shape/scale output rows.

``params = init_offset + W2 · relu(W1 · token + b1) + b2``. In masked mode (the default of the
method) the shape and scale rows of ``W2``, ``b2`` and ``init_offset`` never change: their updates
are replaced by ``−0.0`` (adding −0.0 is an exact identity in IEEE arithmetic, also for ±0 and
whatever the gradient was, NaN included), so after any number of optimiser steps they are
bit-identical to the base head. ``W1`` (the features feeding them) still adapts.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Bool, Float, PyTree

from distill.params import ParamLayout


class PoseHead(eqx.Module):
    """Two-layer feed-forward head with a learned initial offset.

    Args:
        token_dim: pose-token size D; layout: the rig's parameter layout (P = ``layout.size``);
        hidden: hidden width; init_params: ``[P]`` initial offset (e.g. :func:`distill.rest_params`),
        zeros if None; key: PRNG key; out_scale: multiplier on the final layer's initial weights
        (small, so the untrained head outputs ≈ ``init_params``).
    """

    lin1: eqx.nn.Linear
    lin2: eqx.nn.Linear
    init_offset: jax.Array
    layout: ParamLayout = eqx.field(static=True)

    def __init__(
        self,
        token_dim: int,
        layout: ParamLayout,
        hidden: int = 1024,
        init_params=None,
        *,
        key,
        out_scale: float = 1e-2,
    ):
        k1, k2 = jax.random.split(key)
        self.lin1 = eqx.nn.Linear(token_dim, hidden, key=k1)
        lin2 = eqx.nn.Linear(hidden, layout.size, key=k2)
        self.lin2 = eqx.tree_at(
            lambda m: (m.weight, m.bias), lin2, (lin2.weight * out_scale, jnp.zeros(layout.size))
        )
        self.init_offset = (
            jnp.zeros(layout.size) if init_params is None else jnp.asarray(init_params, jnp.float32)
        )
        self.layout = layout

    def __call__(self, token: Float[Array, " D"]) -> Float[Array, " P"]:
        """``token [D]`` → ``params [P]``."""
        return self.init_offset + self.lin2(jax.nn.relu(self.lin1(token)))

    @property
    def token_dim(self) -> int:
        return int(self.lin1.weight.shape[1])

    @property
    def hidden(self) -> int:
        return int(self.lin1.weight.shape[0])


def output_row_mask(layout: ParamLayout, train_shape_scale: bool) -> Bool[np.ndarray, " P"]:
    """``[P]`` bool, True = trainable output row (False on shape and scale unless ``train_shape_scale``)."""
    m = np.ones(layout.size, dtype=bool)
    if not train_shape_scale:
        m[layout.slice("shape")] = False
        m[layout.slice("scale")] = False
    return m


def trainable_mask(head: PoseHead, train_shape_scale: bool) -> PyTree[Bool[Array, "..."]]:
    """A pytree shaped like ``head`` of bool arrays (True = may change). A head of another class
    (e.g. :class:`distill.sam3dbody_head.SAM3DHead`) provides its own ``trainable_mask``."""
    if not isinstance(head, PoseHead):
        return head.trainable_mask(train_shape_scale)
    rows = jnp.asarray(output_row_mask(head.layout, train_shape_scale))
    full = jax.tree_util.tree_map(lambda a: jnp.ones(a.shape, bool), eqx.filter(head, eqx.is_array))
    return eqx.tree_at(
        lambda h: (h.lin2.weight, h.lin2.bias, h.init_offset),
        full,
        (jnp.broadcast_to(rows[:, None], head.lin2.weight.shape), rows, rows),
    )


def freeze_rows(head: PoseHead, train_shape_scale: bool) -> optax.GradientTransformation:
    """An optax transform replacing the frozen entries of updates (or gradients) by −0.0."""
    mask = trainable_mask(head, train_shape_scale)

    def update(updates, state, params=None):
        del params
        return jax.tree_util.tree_map(
            lambda u, m: jnp.where(m, u, jnp.asarray(-0.0, u.dtype)), updates, mask
        ), state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def masked_optimizer(
    inner: optax.GradientTransformation, head: PoseHead, train_shape_scale: bool
) -> optax.GradientTransformation:
    """``chain(freeze, inner, freeze)``: frozen gradients never reach clipping norms or moments,
    and frozen updates are exactly −0.0."""
    f = freeze_rows(head, train_shape_scale)
    return optax.chain(f, inner, f)
