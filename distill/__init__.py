"""Render-in-the-loop distillation: differentiable body, renderer, losses, gating, pose head.

Public surface of the core (see ``docs/distill_api.md``); the trainer lives in its own modules.
"""

from distill.body import BodyOutput as BodyOutput
from distill.body import BodyRig as BodyRig
from distill.body import forward as forward
from distill.body import load_rig as load_rig
from distill.body import make_lod1_sized_rig as make_lod1_sized_rig
from distill.body import make_rig as make_rig
from distill.body import save_rig as save_rig
from distill.config_sections import LossConfig as LossConfig
from distill.crop import CropCamera as CropCamera
from distill.crop import crop_intrinsics as crop_intrinsics
from distill.crop import project_to_crop as project_to_crop
from distill.gating import accept_detection as accept_detection
from distill.gating import accept_teacher as accept_teacher
from distill.gating import fraction_inside as fraction_inside
from distill.gating import mask_iou as mask_iou
from distill.gating import touches_edge as touches_edge
from distill.head import PoseHead as PoseHead
from distill.head import freeze_rows as freeze_rows
from distill.head import masked_optimizer as masked_optimizer
from distill.head import output_row_mask as output_row_mask
from distill.head import trainable_mask as trainable_mask
from distill.losses import TeacherLabels as TeacherLabels
from distill.losses import compute_losses as compute_losses
from distill.losses import depth_loss as depth_loss
from distill.losses import KPT_GROUPS as KPT_GROUPS
from distill.losses import keypoint_groups as keypoint_groups
from distill.losses import keypoint_losses as keypoint_losses
from distill.losses import loss_weights as loss_weights
from distill.losses import normal_loss as normal_loss
from distill.losses import prior_loss as prior_loss
from distill.losses import silhouette_loss as silhouette_loss
from distill.params import ParamLayout as ParamLayout
from distill.params import decode as decode
from distill.params import encode as encode
from distill.params import rest_params as rest_params
from distill.render import Raster as Raster
from distill.render import SilhouetteParams as SilhouetteParams
from distill.render import rasterize as rasterize
from distill.render import soft_silhouette as soft_silhouette
from distill.render import to_teacher_normals as to_teacher_normals
from distill.rig_infant import adult_rig as adult_rig
from distill.rig_infant import infant_rig as infant_rig
