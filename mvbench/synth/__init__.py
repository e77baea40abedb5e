"""The synthetic infant cohort: procedural infants moving on a mat, filmed by a known rig, with
Sapiens-like 2D detections, simulated monocular models and ground truth (``mvbench synth``), and
optionally a caregiver beside the mat (``docs/synthetic.md``)."""

from mvbench.synth.config import SynthConfig as SynthConfig
from mvbench.synth.cohort import COHORT_FILE as COHORT_FILE
from mvbench.synth.cohort import MODEL_SOURCE as MODEL_SOURCE
from mvbench.synth.cohort import REFERENCE_SOURCE as REFERENCE_SOURCE
from mvbench.synth.cohort import TRUE_CALIBRATION as TRUE_CALIBRATION
from mvbench.synth.cohort import caregiver_recordings as caregiver_recordings
from mvbench.synth.cohort import count_recordings as count_recordings
from mvbench.synth.cohort import has_caregiver as has_caregiver
from mvbench.synth.cohort import plan_sessions as plan_sessions
from mvbench.synth.cohort import session_rig as session_rig
from mvbench.synth.cohort import subject_names as subject_names
from mvbench.synth.cohort import write_cohort as write_cohort
from mvbench.synth.caregiver import sample_caregiver_log_scale as sample_caregiver_log_scale
from mvbench.synth.caregiver import sample_caregiver_motion as sample_caregiver_motion
from mvbench.synth.detections import bbox_from_keypoints as bbox_from_keypoints
from mvbench.synth.detections import DetectionNoise as DetectionNoise
from mvbench.synth.detections import sapiens_detections as sapiens_detections
from mvbench.synth.detections import visibility as visibility
from mvbench.synth.models import ModelError as ModelError
from mvbench.synth.models import sample_model_error as sample_model_error
from mvbench.synth.models import simulate_monocular as simulate_monocular
from mvbench.synth.motion import sample_log_scale as sample_log_scale
from mvbench.synth.motion import sample_motion as sample_motion
from mvbench.synth.recording import simulate_recording as simulate_recording
from mvbench.synth.rig import jitter_rig as jitter_rig
from mvbench.synth.rig import look_at as look_at
from mvbench.synth.rig import nominal_rig as nominal_rig
from mvbench.synth.rig import single_camera_rig as single_camera_rig
from mvbench.synth.truth import load_ground_truth as load_ground_truth
