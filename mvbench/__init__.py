"""mvbench: multi-view markerless pose evaluation.

The public surface, one name per line.
"""

import mvbench._kernel_cache  # noqa: F401  (first, before any kernel is defined: numba's cache folder)

from mvbench.camera import Camera as Camera
from mvbench.camera import Rig as Rig
from mvbench.calibfiles import read_rig as read_rig
from mvbench.calibfiles import write_rig as write_rig
from mvbench.errors import InputError as InputError
from mvbench.keypoints import KeypointSet as KeypointSet
from mvbench.keypoints import read_keypoints as read_keypoints
from mvbench.keypoints import write_keypoints as write_keypoints
from mvbench.cohort import load_cohort as load_cohort
from mvbench import layouts as layouts
from mvbench.triangulation import triangulate as triangulate

__version__ = "0.1.0"
