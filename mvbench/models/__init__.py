"""Real 2D pose models on video: top-down ONNX / torch runners, crops, decoders, presets, boxes.

Importing :mod:`mvbench.models.source` registers the ``onnx`` and ``torch`` model-source kinds
(:mod:`mvbench.sources.registry` imports it the first time such a spec is resolved)."""

from mvbench.models.affine import apply_affine as apply_affine
from mvbench.models.affine import crop_images as crop_images
from mvbench.models.affine import invert_affine as invert_affine
from mvbench.models.affine import padded_boxes as padded_boxes
from mvbench.models.affine import warp_matrices as warp_matrices
from mvbench.models.boxes import CsvBoxes as CsvBoxes
from mvbench.models.boxes import KeypointBoxes as KeypointBoxes
from mvbench.models.boxes import keypoint_extent as keypoint_extent
from mvbench.models.boxes import resolve_boxes as resolve_boxes
from mvbench.models.config import PRESETS as PRESETS
from mvbench.models.config import PoseConfig as PoseConfig
from mvbench.models.config import parse_pose_spec as parse_pose_spec
from mvbench.models.decoders import decode_heatmap as decode_heatmap
from mvbench.models.decoders import decode_simcc as decode_simcc
from mvbench.models.decoders import output_to_input as output_to_input
from mvbench.models.source import load_pose_source as load_pose_source
from mvbench.models.topdown import TopDownModel as TopDownModel
from mvbench.models.topdown import normalise as normalise
