"""The feature-source interface: the frozen backbone + decoder's pose token for each crop.

In the published system the token is SAM 3D Body's decoder output for the crop; a lab dumps it
once (``cached``), computes it live (``callable``), or — on the synthetic cohort — uses the fixed
frozen encoder of the truth (``synthetic``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from mvbench.cohort import Recording


@runtime_checkable
class FeatureSource(Protocol):
    """Pose tokens per crop.

    Attributes:
        name: what logs and checkpoints call it.
        token_dim: ``D``, the token length.

    ``tokens(recording, camera, frame_index [T] int, bbox [T, 4] full-image px) -> [T, D] float32``;
    a frame the source has no token for is a row of NaN (the loader skips it; a model source
    reports it missing). ``bbox`` is the crop the student sees (after any crop jitter); sources
    whose tokens do not depend on the crop may ignore it.
    """

    name: str
    token_dim: int

    def tokens(
        self, recording: Recording, camera: str, frame_index: np.ndarray, bbox: np.ndarray
    ) -> np.ndarray: ...
