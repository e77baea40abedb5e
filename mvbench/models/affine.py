"""Top-down crops: person box → padded fixed-aspect box → affine warp to the model's input, and back.

Three pixel conventions, because a trained model only gives correct keypoints when the crop is cut
the way its training pipeline cut it (half a crop pixel is ~1 image pixel for a small infant):

| ``coords`` | warp (image x → input x')                | used by                                    |
| ---------- | ---------------------------------------- | ------------------------------------------ |
| ``centre`` | ``x' = (x − cx)·W/w + (W − 1)/2``        | pixel centres at integers, the toolkit's convention; the default for models without a preset |
| ``mmpose`` | ``x' = (x − cx)·W/w + W/2``              | mmpose ``get_warp_matrix`` (RTMPose, RTMW, MSRA heatmaps) |
| ``udp``    | ``x' = (x − cx)·(W − 1)/w + (W − 1)/2``  | mmpose ``get_udp_warp_matrix`` (UDP: ViTPose, Sapiens) |

``cx`` is the box centre, ``w`` its width, ``W`` the input width (same for y with H, h). The model's
output grid is mapped to input pixels by :func:`mvbench.models.decoders.output_to_input` under the
same convention. All functions are vectorised over boxes; NaN boxes give NaN matrices and
all-zero crops.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Float, UInt8


def padded_boxes(
    bbox: Float[np.ndarray, "n 4"],
    padding: float = 1.25,
    aspect: float = 0.75,
) -> tuple[Float[np.ndarray, "n 2"], Float[np.ndarray, "n 2"]]:
    """``bbox [N, 4]`` (x0, y0, x1, y1 px) → ``(centre [N, 2], size [N, 2])`` of the crop region.

    The box is scaled by ``padding`` about its centre, then its short side is grown until
    ``width / height == aspect`` (SAM 3D Body, Sapiens and mmpose's ``GetBBoxCenterScale`` +
    ``TopdownAffine``: padding 1.25, aspect = input W/H).
    """
    b = np.asarray(bbox, dtype=np.float64).reshape(-1, 4)
    centre = 0.5 * (b[:, :2] + b[:, 2:])
    w = (b[:, 2] - b[:, 0]) * padding
    h = (b[:, 3] - b[:, 1]) * padding
    wide = w > aspect * h
    w, h = np.where(wide, w, h * aspect), np.where(wide, w / aspect, h)
    return centre, np.stack([w, h], axis=-1)


def warp_matrices(
    centre: Float[np.ndarray, "n 2"],
    size: Float[np.ndarray, "n 2"],
    input_wh: tuple[int, int],
    coords: str = "centre",
) -> Float[np.ndarray, "n 2 3"]:
    """``[N, 2, 3]`` affine maps from image px to model-input px (no rotation).

    Args:
        centre, size: ``[N, 2]`` crop region (from :func:`padded_boxes`), image px.
        input_wh: model input (W, H) px.
        coords: ``centre`` | ``mmpose`` | ``udp`` (module docstring).
    """
    W, H = input_wh
    if coords == "udp":
        span, offset = np.array([W - 1.0, H - 1.0]), np.array([(W - 1) / 2, (H - 1) / 2])
    elif coords == "mmpose":
        span, offset = np.array([W, H], float), np.array([W / 2, H / 2])
    elif coords == "centre":
        span, offset = np.array([W, H], float), np.array([(W - 1) / 2, (H - 1) / 2])
    else:
        raise ValueError(f"unknown pixel convention {coords!r} (centre, mmpose, udp)")
    s = span / np.asarray(size, dtype=np.float64)  # [N, 2] input px per image px
    M = np.zeros((len(s), 2, 3))
    M[:, 0, 0], M[:, 1, 1] = s[:, 0], s[:, 1]
    M[:, :, 2] = offset - s * np.asarray(centre, dtype=np.float64)
    return M


def invert_affine(M: Float[np.ndarray, "n 2 3"]) -> Float[np.ndarray, "n 2 3"]:
    """Inverse of ``[N, 2, 3]`` affine maps (any 2×2 linear part)."""
    A, t = M[:, :, :2], M[:, :, 2]
    ok = np.isfinite(M).all(axis=(1, 2))
    Ai = np.full_like(A, np.nan)
    Ai[ok] = np.linalg.inv(A[ok])
    return np.concatenate([Ai, -np.einsum("nij,nj->ni", Ai, t)[:, :, None]], axis=2)


def apply_affine(
    M: Float[np.ndarray, "n 2 3"], points: Float[np.ndarray, "n joints 2"]
) -> Float[np.ndarray, "n joints 2"]:
    """Map ``points [N, J, 2]`` through ``M [N, 2, 3]``."""
    return np.einsum("nij,nkj->nki", M[:, :, :2], points) + M[:, None, :, 2]


def crop_images(
    images: UInt8[np.ndarray, "n h w 3"] | Sequence[UInt8[np.ndarray, "h w 3"]],
    M: Float[np.ndarray, "n 2 3"],
    input_wh: tuple[int, int],
) -> UInt8[np.ndarray, "n crop_h crop_w 3"]:
    """``images [N, H, W, 3]`` uint8 (an array or a list of frames) cut through ``M [N, 2, 3]`` → ``[N, h, w, 3]`` uint8 crops.

    Bilinear; outside the frame is black (the value mmpose and Sapiens pad with). A NaN matrix (no
    box) gives a black crop.
    """
    import cv2

    W, H = input_wh
    out = np.zeros((len(images), H, W, 3), dtype=np.uint8)
    for i in range(len(images)):  # OpenCV warps one image per call; everything around it is batched
        if np.all(np.isfinite(M[i])):
            cv2.warpAffine(
                images[i],
                M[i],
                (W, H),
                dst=out[i],
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
    return out
