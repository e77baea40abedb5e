"""The "pretrained" base head: a pose head fitted once to adult bodies, then applied to infants.

Stands in for SAM 3D Body's released head. It is fitted in closed form: the first layer is a
seeded random map with paired rows ``[V; −V]`` (so its ReLU features keep every linear function of
the token) and the second layer (with its bias) is the ridge-regression readout from the hidden
features of **adult** tokens (:class:`~distill.features.synthetic.SyntheticEncoder` without the
domain shift) to their true parameters. The samples have child-to-adult proportions
(``u · skeleton.ADULT_LOG_SCALE``, ``u ∈ [0.1, 1]``, mostly far from infant) and broad poses seen from the front. Infants
lie outside that range and are seen through the domain shift, so the base head's infant
predictions are biased toward adult proportions and off in pose and placement — the gap
distillation closes. Everything is a deterministic function of the seeds, so ``--model base`` means
the same head on every run and machine (up to BLAS float rounding).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float

from mvbench import skeleton

if TYPE_CHECKING:
    from distill.body import BodyRig
    from distill.features.synthetic import SyntheticEncoder
    from distill.head import PoseHead


def adult_samples(
    rig: BodyRig, n: int, seed: int, adult_fraction_min: float = 0.1, pose_spread: float = 0.45
) -> Float[np.ndarray, "n P"]:
    """``[n, P]`` parameter vectors of adult bodies under ``rig``'s layout (camera frame).

    Views: facing the camera at any in-plane angle, tilted ≤ 1 rad; body 0.9–3 m away within ±0.2
    of the optical axis (tan).
    Pose: ball joints ``N(0, pose_spread)`` rad per axis, elbows and knees 0–2 rad, fingers 0–1.2 rad;
    proportions ``u · ADULT_LOG_SCALE + N(0, 0.05)``, ``u ~ U(adult_fraction_min, 1)``.
    """
    from scipy.spatial.transform import Rotation

    from distill.params import encode

    rng = np.random.default_rng(seed)
    J = skeleton.N_JOINTS
    # views: facing the camera (body z toward −z_cam, body y up = −y_cam), any in-plane angle,
    # tilted up to 1 rad about a random in-plane axis
    face = np.array([[-1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    roll = Rotation.from_rotvec(np.stack([np.zeros(n), np.zeros(n), rng.uniform(-np.pi, np.pi, n)], -1))
    ax = rng.normal(size=(n, 2))
    ax = np.concatenate([ax / np.linalg.norm(ax, axis=1, keepdims=True), np.zeros((n, 1))], 1)
    tilt = Rotation.from_rotvec(ax * rng.uniform(0, 1.0, (n, 1)))
    root_R = (roll * tilt).as_matrix() @ face
    tz = np.exp(rng.uniform(np.log(900.0), np.log(3000.0), n))
    txy = rng.uniform(-0.2, 0.2, (n, 2)) * tz[:, None]
    root_t = np.concatenate([txy, tz[:, None]], -1)
    rv = np.zeros((n, J, 3))
    rv[:, skeleton.BALL_JOINTS] = rng.normal(0, pose_spread, (n, len(skeleton.BALL_JOINTS), 3))
    hinges = skeleton.HINGE_JOINTS
    ang = rng.uniform(0.0, 2.0, (n, len(hinges)))
    fingers = np.isin(hinges, skeleton.FINGER_JOINTS)
    ang[:, fingers] = rng.uniform(0.0, 1.2, (n, int(fingers.sum())))
    rv[:, hinges] = ang[..., None] * skeleton.HINGE_AXES[hinges]
    # adults and children: proportions from near-infant (u = 0.1) to adult (u = 1)
    u = rng.uniform(adult_fraction_min, 1.0, (n, 1))
    log_scale = u * skeleton.ADULT_LOG_SCALE + rng.normal(0, 0.05, (n, len(skeleton.SCALE_GROUPS)))
    expression = rng.uniform(0, 0.5, (n, skeleton.N_EXPRESSION))
    return encode(rig, root_R, root_t, rv, log_scale, expression)


def fit_base_head(
    rig: BodyRig,
    encoder: SyntheticEncoder,
    hidden: int = 512,
    seed: int = 0,
    n_samples: int = 4096,
    ridge: float = 1e-2,
    feature_gain: float = 1.0,
) -> PoseHead:
    """The base :class:`distill.head.PoseHead` (deterministic for its arguments).

    Args:
        rig: the student rig (its layout sizes the output).
        encoder: the synthetic encoder (``encode(z, infant=False)`` gives adult tokens).
        hidden: head width; seed: first-layer initialisation and adult-sample seed.
        n_samples: adult samples in the fit; ridge: Tikhonov weight relative to the mean feature energy;
        feature_gain: scale of the first layer's rows (hidden-feature magnitude).
    """
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from distill.head import PoseHead
    from distill.params import rest_params

    z = adult_samples(rig, n_samples, seed + 1)
    tokens = encoder.encode(z, infant=False)
    offset = rest_params(rig, tz_mm=1500.0).astype(np.float32)
    head = PoseHead(
        encoder.token_dim,
        rig.layout,
        hidden=hidden,
        init_params=jnp.asarray(offset),
        key=jax.random.PRNGKey(seed),
    )
    # first layer: paired rows [V; −V] so relu features keep every linear function of the token
    # (relu(u) − relu(−u) = u); the readout below is then an (approximately) linear inverse
    k = jax.random.fold_in(jax.random.PRNGKey(seed), 1)
    half = (hidden + 1) // 2
    V = jax.random.normal(k, (half, encoder.token_dim)) * (feature_gain / np.sqrt(encoder.token_dim))
    W1 = jnp.concatenate([V, -V])[:hidden].astype(head.lin1.weight.dtype)
    head = eqx.tree_at(lambda m: (m.lin1.weight, m.lin1.bias), head, (W1, jnp.zeros_like(head.lin1.bias)))
    h = np.asarray(jax.vmap(lambda t: jax.nn.relu(head.lin1(t)))(jnp.asarray(tokens)), np.float64)
    X = np.concatenate([h, np.ones((len(h), 1))], 1)
    Y = z - np.asarray(head.init_offset, np.float64)
    G = X.T @ X
    lam = ridge * np.trace(G) / G.shape[0]
    W = np.linalg.solve(G + lam * np.eye(G.shape[0]), X.T @ Y)  # [hidden + 1, P]
    weight = jnp.asarray(W[:-1].T, head.lin2.weight.dtype)
    bias = jnp.asarray(W[-1], head.lin2.bias.dtype)
    return eqx.tree_at(lambda m: (m.lin2.weight, m.lin2.bias), head, (weight, bias))
