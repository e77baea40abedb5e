"""The teacher interface: pseudo-labels for one crop of one frame.

A teacher labels the crop the loader asks for (``bbox`` in full-image px, from the detector, with
the loader's crop-scale jitter applied) at the crop size of the run. A teacher that can only give
labels for a fixed crop (e.g. cached labels) returns its own ``bbox``; the loader then builds the
crop camera from the label's ``bbox``, so labels and the student always see the same crop.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Mapping, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from mvbench.cohort import Recording

LABEL_KEYS = ("keypoints", "depth", "normals", "segmentation", "mask", "det_score", "bbox", "mask_area_px")


@dataclasses.dataclass
class TeacherLabel:
    """Pseudo-labels of one crop (crop pixels, H × W; OpenCV pixel convention).

    Attributes:
        keypoints: ``[308, 3]`` float32 — x, y in crop px, confidence in [0, 1]; NaN or confidence 0
            = missing (Goliath-308 layout).
        depth: ``[H, W]`` float32 relative depth (any affine map of camera z; NaN/0 off the body).
        normals: ``[H, W, 3]`` float32 unit surface normals in the teacher's convention (camera
            frame, facing the camera); 0 off the body.
        segmentation: ``[H, W]`` int32 body-part classes (0 = background; ids are the teacher's).
        mask: ``[H, W]`` bool — the infant mask from the detector (not the teacher's segmentation).
        det_score: detection score of the infant, in [0, 1].
        bbox: ``[4]`` float32 x0, y0, x1, y1 full-image px: the detector box the crop was made from
            (``distill.crop.CropCamera.from_bbox``: padding 1.25, aspect 0.75, the run's crop size).
        mask_area_px: infant mask area in full-image pixels (the acceptance gate's ≥ 5000 px).
        touches_edge: whether the detection runs off the full frame.
    """

    keypoints: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    segmentation: np.ndarray
    mask: np.ndarray
    det_score: float
    bbox: np.ndarray
    mask_area_px: float
    touches_edge: bool = False

    def arrays(self) -> dict:
        """The label as a dict of numpy arrays (what the cached format stores)."""
        return dict(
            keypoints=np.asarray(self.keypoints, np.float32),
            depth=np.asarray(self.depth, np.float32),
            normals=np.asarray(self.normals, np.float32),
            segmentation=np.asarray(self.segmentation, np.int32),
            mask=np.asarray(self.mask, bool),
            det_score=np.float32(self.det_score),
            bbox=np.asarray(self.bbox, np.float32),
            mask_area_px=np.float32(self.mask_area_px),
            touches_edge=np.bool_(self.touches_edge),
        )

    @classmethod
    def from_arrays(cls, a: Mapping[str, Any]) -> "TeacherLabel":
        return cls(
            keypoints=np.asarray(a["keypoints"], np.float32),
            depth=np.asarray(a["depth"], np.float32),
            normals=np.asarray(a["normals"], np.float32),
            segmentation=np.asarray(a["segmentation"], np.int32),
            mask=np.asarray(a["mask"], bool),
            det_score=float(a["det_score"]),
            bbox=np.asarray(a["bbox"], np.float32),
            mask_area_px=float(a["mask_area_px"]),
            touches_edge=bool(a["touches_edge"]) if "touches_edge" in a else False,
        )


@runtime_checkable
class Teacher(Protocol):
    """Something that labels crops.

    Attributes:
        name: what the logs call it.
        fixed_crop: True when labels exist only for the teacher's own crop (no crop jitter).

    ``label(recording, camera, frame_index, bbox, crop_hw)`` returns a :class:`TeacherLabel` for the
    crop of ``bbox`` (``[4]`` full-image px) at ``crop_hw`` = (H, W), or ``None`` when the teacher has
    nothing for that frame (the loader skips it like a gate rejection).
    """

    name: str
    fixed_crop: bool

    def label(
        self, recording: Recording, camera: str, frame_index: int, bbox: np.ndarray, crop_hw: tuple[int, int]
    ) -> TeacherLabel | None: ...
