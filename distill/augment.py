"""Training-time augmentation of the features' input: photometric changes of the crop image.

The loader draws one :class:`Photometric` per training sample (validation samples get none) from
its own random stream and hands it to the feature source with the crop's box; the teacher labels
the **unaugmented** crop, so augmentation changes what the student sees and never its labels.
Crop-scale (and shift) augmentation is the loader's bbox jitter (:func:`distill.loader.jitter_bbox`):
the feature source gets the jittered box and the labels are made for that same crop.

Which augmentations a run can have depends on where its pose tokens are made:

* ``module:`` (callable) sources that compute tokens from the frame: all of them — the function
  receives ``augment=[Photometric | None, ...]`` (one per frame, when its signature has an
  ``augment`` parameter) and applies :func:`apply_photometric` to the crop before its backbone;
* ``cached:`` tokens were made once, for the lab's own crop: none at training time (photometric and
  crop-scale augmentation happen where the tokens are dumped — dump several augmented copies);
* ``synthetic`` tokens come from the ground-truth body, not from pixels: crop jitter changes the
  crop camera and the labels; photometric augmentation has no image to act on.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Photometric:
    """One draw: ``out = (gain · (img − mean) · contrast + mean) + brightness``, then a Gaussian blur.

    Attributes:
        brightness: additive offset, fraction of the full range (image in [0, 1]).
        contrast: multiplier of the deviation from the image mean.
        colour: ``(r, g, b)`` per-channel gains.
        blur_px: Gaussian blur σ in crop px (0 = none).
    """

    brightness: float = 0.0
    contrast: float = 1.0
    colour: tuple = (1.0, 1.0, 1.0)
    blur_px: float = 0.0

    @property
    def identity(self) -> bool:
        return self == Photometric()


def sample_photometric(
    rng: np.random.Generator, brightness: float, contrast: float, colour: float, blur_max_px: float
) -> Photometric:
    """Brightness ``U(−b, b)``, contrast and colour gains ``exp(U(−j, j))``, blur σ ``U(0, blur_max_px)``."""
    b = rng.uniform(-brightness, brightness) if brightness > 0 else 0.0
    c = float(np.exp(rng.uniform(-contrast, contrast))) if contrast > 0 else 1.0
    g = tuple(float(x) for x in np.exp(rng.uniform(-colour, colour, 3))) if colour > 0 else (1.0, 1.0, 1.0)
    s = rng.uniform(0.0, blur_max_px) if blur_max_px > 0 else 0.0
    return Photometric(float(b), c, g, float(s))


def apply_photometric(image: np.ndarray, aug: Photometric | None) -> np.ndarray:
    """``image [H, W, 3]`` (float in [0, 1], or uint8) → augmented, same dtype and range (clipped)."""
    if aug is None or aug.identity:
        return image
    from scipy.ndimage import gaussian_filter

    is_int = np.issubdtype(image.dtype, np.integer)
    x = image.astype(np.float32) / (255.0 if is_int else 1.0)
    mean = x.mean(axis=(0, 1), keepdims=True)
    x = (x - mean) * aug.contrast + mean
    x = x * np.asarray(aug.colour, np.float32) + aug.brightness
    if aug.blur_px > 0:
        x = gaussian_filter(x, sigma=(aug.blur_px, aug.blur_px, 0.0), mode="nearest")
    x = np.clip(x, 0.0, 1.0)
    return (np.round(x * 255.0).astype(image.dtype)) if is_int else x.astype(image.dtype)
