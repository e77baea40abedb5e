"""The synthetic frozen encoder: a fixed map from true body parameters to a pose token.

Stands in for SAM 3D Body's frozen backbone + decoder on the synthetic cohort. The token is
``tanh(A · (z' + δ − c) / s + b)``: ``z`` the true parameter vector in the camera frame
(:func:`distill.params.encode` under the student rig's layout) made scale-invariant (``z'``: the mean
scale coefficient — overall body size — is removed from the scale coefficients and from log tz,
since a crop shows apparent size only), ``c``/``s`` a fixed centring, ``A`` a fixed random ``[D, P]``
map and ``b`` a fixed bias (all from ``seed``). ``δ`` is the **domain shift**: for infant crops the
frozen backbone misreads the limbs by a fixed body-pose offset (``domain_shift`` rad-scale std per
body-pose entry), the same for every infant and view; adult crops (what the "pretrained" base head
was fitted on, :mod:`distill.base_head`) have none. With the adult proportion prior of the base
head's fit, the base head starts biased toward adult proportions and off in pose; distillation on
infants removes the pose part (the masked shape/scale readout keeps most of the proportion bias).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int

from distill.params import ParamLayout

if TYPE_CHECKING:
    from distill.body import BodyRig
    from mvbench.cohort import Recording


class SyntheticEncoder:
    """The fixed encoder (pure numpy; deterministic for its arguments).

    Args:
        layout: the student's parameter layout (``P`` = ``layout.size``).
        centre: ``[P]`` parameter vector subtracted first (e.g. the adult rest pose at 1.5 m).
        token_dim: ``D``.
        seed: fixes ``A``, ``b`` and the shift direction.
        domain_shift: size of the infant shift (0 = none).
        gain: pre-activation scale.
    """

    def __init__(
        self,
        layout: ParamLayout,
        centre: np.ndarray,
        token_dim: int = 256,
        seed: int = 1234,
        domain_shift: float = 0.1,
        gain: float = 0.5,
    ):
        rng = np.random.default_rng(seed)
        P = layout.size
        self.layout, self.token_dim = layout, int(token_dim)
        self.centre = np.asarray(centre, np.float64)
        scale = np.ones(P)
        cam = layout.slice("cam")
        scale[cam] = (0.05, 0.05, 0.1)  # where the body is matters more than its pose detail
        self.scale = scale
        self.A = rng.normal(size=(token_dim, P)) * gain / np.sqrt(P)
        self._scale_idx = np.arange(P)[layout.slice("scale")]
        self._logtz = np.arange(P)[cam][2]
        self.b = rng.normal(size=token_dim) * 0.1
        # the domain shift: the frozen backbone misreads infant limbs by a fixed body-pose offset
        # (a bias toward the poses it was trained on), the same for every infant and view
        self.shift = np.zeros(P)
        pose = layout.slice("body_pose")
        self.shift[pose] = domain_shift * rng.normal(size=pose.stop - pose.start)

    def encode(self, z: np.ndarray, infant: bool = True) -> np.ndarray:
        """``[..., P]`` parameters → ``[..., D]`` float32 tokens (NaN rows stay NaN)."""
        x = np.array(z, dtype=np.float64)
        # An image shows apparent size, not absolute size: a body k× larger and k× farther looks
        # the same. The common log-scale factor is removed from the scale coefficients and log tz.
        g = x[..., self._scale_idx].mean(-1, keepdims=True)
        x[..., self._scale_idx] -= g
        x[..., self._logtz] -= g[..., 0]
        if infant:
            x = x + self.shift
        x = (x - self.centre) / self.scale
        pre = x @ self.A.T + self.b
        return np.tanh(pre).astype(np.float32)


def default_encoder(
    rig: BodyRig, token_dim: int = 256, seed: int = 1234, domain_shift: float = 0.1
) -> SyntheticEncoder:
    """The encoder for a student rig: centred on its rest pose at 1.5 m."""
    from distill.params import rest_params

    return SyntheticEncoder(rig.layout, rest_params(rig, tz_mm=1500.0), token_dim, seed, domain_shift)


class SyntheticFeatures:
    """Feature source over a synthetic cohort: the encoder applied to each frame's truth.

    Tokens do not depend on the crop (the parameters are in the camera frame), so crop jitter only
    changes the teacher's crop and the crop camera. Frames without ground truth give NaN rows.
    """

    fixed_crop = False

    def __init__(self, rig, encoder: SyntheticEncoder):
        self.rig, self.encoder = rig, encoder
        self.token_dim = encoder.token_dim
        self.name = "synthetic"

    def tokens(
        self,
        recording: Recording,
        camera: str,
        frame_index: Int[np.ndarray, " T"],
        bbox: Float[np.ndarray, "T 4"] | None = None,
    ) -> np.ndarray:
        from distill.truth import true_params

        z, valid = true_params(self.rig, recording, camera, frame_index)
        tok = self.encoder.encode(z, infant=True)
        tok[~valid] = np.nan
        return tok
