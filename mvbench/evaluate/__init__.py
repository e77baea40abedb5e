"""The evaluation harness: sample, build the cached reference, score every model
on every recording, pool per infant and summarise."""

from mvbench.evaluate.accuracy import error_summary_mm as error_summary_mm
from mvbench.evaluate.accuracy import reference_errors_mm as reference_errors_mm
from mvbench.evaluate.accuracy import worst_camera as worst_camera
from mvbench.evaluate.accuracy import worst_of as worst_of
from mvbench.evaluate.harness import EvalOptions as EvalOptions
from mvbench.evaluate.harness import Evaluation as Evaluation
from mvbench.evaluate.harness import run_evaluation as run_evaluation
from mvbench.evaluate.harness import select_recordings as select_recordings
from mvbench.evaluate.reference import Reference as Reference
from mvbench.evaluate.reference import ReferenceParams as ReferenceParams
from mvbench.evaluate.reference import load_or_build_reference as load_or_build_reference
from mvbench.evaluate.sampling import sampled_frames as sampled_frames
from mvbench.evaluate.score import METRICS as METRICS
from mvbench.evaluate.score import ModelOutput as ModelOutput
from mvbench.evaluate.score import ScoreParams as ScoreParams
from mvbench.evaluate.score import score_recording as score_recording
from mvbench.evaluate.unit import EvalConfig as EvalConfig
from mvbench.evaluate.unit import evaluate_recording as evaluate_recording
