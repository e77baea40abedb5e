"""Multi-view and same-view metrics: pure functions on arrays, no I/O."""

from mvbench.metrics.consistency import consistency as consistency
from mvbench.metrics.pck import pck as pck
from mvbench.metrics.procrustes import pa_mpjpe as pa_mpjpe
from mvbench.metrics.procrustes import umeyama as umeyama
from mvbench.metrics.reprojection import gc as gc
from mvbench.metrics.reprojection import mean_reprojection as mean_reprojection
from mvbench.metrics.reprojection import reprojection_errors as reprojection_errors
from mvbench.metrics.summary import NIQR_FACTOR as NIQR_FACTOR
from mvbench.metrics.summary import Summary as Summary
from mvbench.metrics.summary import niqr as niqr
from mvbench.metrics.summary import summarize as summarize
