"""Model sources: things the harness scores (the `--model` SPEC kinds: ``docs/cli.md``)."""

from mvbench.sources.base import ENTRY_POINT_GROUP as ENTRY_POINT_GROUP
from mvbench.sources.base import ModelSource as ModelSource
from mvbench.sources.base import ModelSpec as ModelSpec
from mvbench.sources.base import known_specs as known_specs
from mvbench.sources.base import parse_model_arg as parse_model_arg
from mvbench.sources.base import registered_models as registered_models
from mvbench.sources.base import resolve as resolve
from mvbench.sources.keypoints import KeypointsSource as KeypointsSource
from mvbench.sources.module import parse_module_spec as parse_module_spec
from mvbench.sources.registry import kinds as kinds
from mvbench.sources.registry import register_source as register_source
from mvbench.sources.spec import Spec as Spec
from mvbench.sources.spec import parse_spec as parse_spec
from mvbench.sources.video import FrameModel as FrameModel
from mvbench.sources.video import read_frames as read_frames
