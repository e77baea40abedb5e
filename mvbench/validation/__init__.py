"""The one validation layer: every input the toolkit reads is checked here, where it is read.

Readers call these checks at load time (keypoint files in :mod:`mvbench.keypoints`, model outputs in
the evaluation harness, calibration files in :mod:`mvbench.calibfiles`, session and cohort trees in
:mod:`mvbench.cohort`), so ``mvbench validate`` and every other command accept and reject exactly
the same files. A check raises :class:`~mvbench.errors.InputError` whose message is one line: the
file (or model and camera), the field, what is wrong and how to fix it.

What is *not* an error: missing detections (NaN coordinates or confidence 0), missing cameras,
cameras with fewer frames. Those are normal in infant video and are handled where they are scored.

One module per kind of input: ``_keypoints`` (names, keypoint arrays), ``_cameras`` (calibration
files), ``_cohort`` (session files and cohort trees). These checks read nothing themselves: a keypoint
file judged whole is :mod:`mvbench.keypoint_checks` (it reads the file), a model's output is checked by
:func:`mvbench.sources.base.check_model_output`.
"""

from mvbench.validation._cameras import RIG_SPREAD_MM as RIG_SPREAD_MM
from mvbench.validation._cameras import check_camera as check_camera
from mvbench.validation._cameras import check_camera_section as check_camera_section
from mvbench.validation._cameras import check_distortion as check_distortion
from mvbench.validation._cameras import check_image_size as check_image_size
from mvbench.validation._cameras import check_intrinsics as check_intrinsics
from mvbench.validation._cameras import check_rig_scale as check_rig_scale
from mvbench.validation._cameras import check_rig_triangulable as check_rig_triangulable
from mvbench.validation._cameras import check_rotation as check_rotation
from mvbench.validation._cameras import infer_translation_units as infer_translation_units
from mvbench.validation._cohort import check_session_fields as check_session_fields
from mvbench.validation._cohort import check_source_present as check_source_present
from mvbench.validation._cohort import PREDICT_HINT as PREDICT_HINT
from mvbench.validation._cohort import cohort_tree_problems as cohort_tree_problems
from mvbench.validation._cohort import listed_but_missing as listed_but_missing
from mvbench.validation._cohort import looks_like_session as looks_like_session
from mvbench.validation._keypoints import check_name as check_name
from mvbench.validation._keypoints import check_keypoint_arrays as check_keypoint_arrays
from mvbench.validation._keypoints import check_keypoint_set as check_keypoint_set
from mvbench.validation._keypoints import check_row_counts as check_row_counts
from mvbench.validation._keypoints import disjoint_cameras as disjoint_cameras
from mvbench.validation._keypoints import outside_image as outside_image
