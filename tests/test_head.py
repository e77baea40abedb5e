"""Pose head: output, and shape/scale rows bit-identical after optimiser steps in masked mode."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from distill.head import PoseHead, masked_optimizer, output_row_mask
from distill.params import ParamLayout

LAYOUT = ParamLayout(n_ball=3, n_hinge=2, n_shape=4, n_scale=5, n_hand=2, n_expr=3)


def train(train_shape_scale, steps=3):
    head = PoseHead(
        16, LAYOUT, hidden=32, init_params=np.linspace(-1, 1, LAYOUT.size), key=jax.random.PRNGKey(0)
    )
    opt = masked_optimizer(
        optax.chain(optax.clip_by_global_norm(1.0), optax.adam(1e-2)), head, train_shape_scale
    )
    state = opt.init(eqx.filter(head, eqx.is_array))
    tok = jax.random.normal(jax.random.PRNGKey(1), (8, 16))
    target = jax.random.normal(jax.random.PRNGKey(2), (8, LAYOUT.size))

    @eqx.filter_jit
    def step(h, s):
        g = eqx.filter_grad(lambda m: jnp.mean((jax.vmap(m)(tok) - target) ** 2))(h)
        u, s = opt.update(g, s, eqx.filter(h, eqx.is_array))
        return eqx.apply_updates(h, u), s

    new = head
    for _ in range(steps):
        new, state = step(new, state)
    return head, new


def rows(h):
    sl = np.r_[LAYOUT.slice("shape"), LAYOUT.slice("scale")]
    return [np.asarray(h.lin2.weight)[sl], np.asarray(h.lin2.bias)[sl], np.asarray(h.init_offset)[sl]]


def test_masked_rows_bit_identical_others_change():
    base, new = train(False)
    for a, b in zip(rows(base), rows(new)):
        assert a.tobytes() == b.tobytes()
    keep = output_row_mask(LAYOUT, False)
    assert not np.array_equal(np.asarray(base.lin2.weight)[keep], np.asarray(new.lin2.weight)[keep])
    assert not np.array_equal(np.asarray(base.init_offset)[keep], np.asarray(new.init_offset)[keep])
    assert not np.array_equal(np.asarray(base.lin1.weight), np.asarray(new.lin1.weight))
    tok = jnp.ones(16)
    sl = np.r_[LAYOUT.slice("shape"), LAYOUT.slice("scale")]
    assert not np.array_equal(np.asarray(base(tok))[sl], np.asarray(new(tok))[sl])  # features still adapt


def test_lambda_ss_mode_trains_shape_scale_rows():
    base, new = train(True)
    assert all(not np.array_equal(a, b) for a, b in zip(rows(base), rows(new)))


def test_head_starts_at_init_params():
    init = np.linspace(-1, 1, LAYOUT.size)
    head = PoseHead(16, LAYOUT, hidden=32, init_params=init, key=jax.random.PRNGKey(0))
    out = head(jax.random.normal(jax.random.PRNGKey(3), (16,)))
    assert out.shape == (LAYOUT.size,) and np.abs(np.asarray(out) - init).max() < 0.1
    m = output_row_mask(LAYOUT, False)
    assert m.sum() == LAYOUT.size - 9 and not m[LAYOUT.slice("shape")].any()
