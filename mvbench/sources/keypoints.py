"""``keypoints:SOURCE``: a model's outputs already stored in the cohort as keypoint files."""

from __future__ import annotations

import hashlib

import numpy as np

from mvbench.keypoints import KeypointSet


class KeypointsSource:
    """Reads ``<recording>/keypoints/<source>/<camera>.npz`` (DESIGN §4).

    Args:
        source: the folder name under ``keypoints/`` (e.g. ``sapiens``, ``sam3d-sim``).
    """

    def __init__(self, source: str):
        self.source = source
        self.name = source

    def __repr__(self) -> str:
        return f"KeypointsSource({self.source!r})"

    def predict(self, recording, camera: str, frame_index: np.ndarray) -> KeypointSet | None:
        """The file's frames that are in ``frame_index``; ``None`` when the camera's file is absent.

        Raises:
            InputError: the file exists but is unreadable or invalid.
        """
        path = recording.keypoint_path(self.source, camera)
        if not path.exists():
            return None
        return recording.load(self.source, camera, frames=np.asarray(frame_index))

    def fingerprint(self, recording) -> str:
        """Sizes and mtimes of this source's files for ``recording``."""
        d = recording.path / "keypoints" / self.source
        h = hashlib.sha1(self.source.encode())
        if d.is_dir():
            for p in sorted(d.glob("*.npz")):
                st = p.stat()
                h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
        return h.hexdigest()
