"""Pose tokens read from disk (what a lab dumps from SAM 3D Body's decoder).

Schema: ``DIR/<subject>/<session>/<recording>/<camera>.npz`` with

| key           | dtype, shape      | meaning                                   |
| ------------- | ----------------- | ----------------------------------------- |
| ``tokens``    | float32 (T, D)    | the decoder's pose token per frame        |
| ``frame_index`` | int64 (T,)      | frame numbers (as in the keypoint files)  |

(``<camera>.npy`` holding only ``tokens`` for *every* frame of the video, row = frame number, is
read too.) Tokens are for the crop the lab used when dumping them; crop jitter cannot change them.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int

from mvbench import io
from mvbench.errors import InputError

if TYPE_CHECKING:
    from mvbench.cohort import Recording


def token_path(root: Path, recording: Recording, camera: str, ext: str = ".npz") -> Path:
    s = recording.session
    return Path(root) / s.subject / s.name / recording.name / f"{camera}{ext}"


def write_tokens(
    root: str | os.PathLike, recording: Recording, camera: str, frame_index: np.ndarray, tokens: np.ndarray
) -> Path:
    """Write one camera's tokens in the cached schema (atomically)."""
    path = token_path(root, recording, camera)
    io.save_npz(path, tokens=np.asarray(tokens, np.float32), frame_index=np.asarray(frame_index, np.int64))
    return path


class CachedFeatures:
    """Tokens from ``DIR`` (schema above).

    Args:
        root: the token directory.
        token_dim: expected ``D`` (checked against the files; None = take the first file's).
    """

    fixed_crop = True

    def __init__(self, root, token_dim: int | None = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(self.root, "token directory not found")
        self.name = f"cached:{self.root}"
        self._dim = token_dim

    @property
    def token_dim(self) -> int:
        if self._dim is None:
            first = next(iter(sorted(self.root.rglob("*.np[yz]"))), None)
            if first is None:
                raise InputError(self.root, "no token files (*.npz / *.npy) found")
            self._dim = int(self._read(str(first))[1].shape[1])
        return self._dim

    @functools.lru_cache(maxsize=64)
    def _read(self, path: str) -> tuple[np.ndarray | None, np.ndarray]:
        p = Path(path)
        try:
            if p.suffix == ".npy":
                tok = np.load(p, allow_pickle=False)
                return None, np.asarray(tok, np.float32)
            with np.load(p, allow_pickle=False) as z:
                return np.asarray(z["frame_index"], np.int64), np.asarray(z["tokens"], np.float32)
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(p, f"unreadable token file ({type(exc).__name__}: {exc})") from None

    def tokens(
        self,
        recording: Recording,
        camera: str,
        frame_index: Int[np.ndarray, " T"],
        bbox: Float[np.ndarray, "T 4"] | None = None,
    ) -> np.ndarray:
        frame_index = np.asarray(frame_index, np.int64)
        out = np.full((len(frame_index), self.token_dim), np.nan, np.float32)
        for ext in (".npz", ".npy"):
            p = token_path(self.root, recording, camera, ext)
            if p.is_file():
                break
        else:
            return out
        fi, tok = self._read(str(p))
        if tok.ndim != 2 or tok.shape[1] != self.token_dim:
            raise InputError(p, f"tokens must be (T, {self.token_dim}), got {tok.shape}")
        if fi is None:
            ok = (frame_index >= 0) & (frame_index < len(tok))
            out[ok] = tok[frame_index[ok]]
            return out
        pos = np.searchsorted(fi, frame_index)
        pos_c = np.clip(pos, 0, len(fi) - 1)
        ok = (pos < len(fi)) & (fi[pos_c] == frame_index)
        out[ok] = tok[pos_c[ok]]
        return out
