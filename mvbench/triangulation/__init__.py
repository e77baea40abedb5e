"""Robust, confidence-weighted multi-view triangulation and its files (``docs/formats.md``)."""

from mvbench.triangulation._io import read_triangulation as read_triangulation
from mvbench.triangulation._io import write_triangulation as write_triangulation
from mvbench.triangulation._triangulate import METHODS as METHODS
from mvbench.triangulation._triangulate import SOLVES as SOLVES
from mvbench.triangulation._triangulate import Triangulation as Triangulation
from mvbench.triangulation._triangulate import adaptive_sigma_px as adaptive_sigma_px
from mvbench.triangulation._triangulate import describe_method as describe_method
from mvbench.triangulation._triangulate import triangulate as triangulate
from mvbench.triangulation._temporal import smooth_trajectories as smooth_trajectories
from mvbench.triangulation._temporal import whittaker_lambda as whittaker_lambda
from mvbench.triangulation.recording import FailureCounts as FailureCounts
from mvbench.triangulation.recording import failure_counts as failure_counts
from mvbench.triangulation.recording import on_grid as on_grid
from mvbench.triangulation.recording import regular_grid as regular_grid
from mvbench.triangulation.recording import smooth_on_grid as smooth_on_grid
from mvbench.triangulation.recording import stack_cameras as stack_cameras
from mvbench.triangulation._diagnostics import CameraDiagnostics as CameraDiagnostics
from mvbench.triangulation._diagnostics import camera_diagnostics as camera_diagnostics
from mvbench.triangulation._diagnostics import suspect_cameras as suspect_cameras
from mvbench.triangulation.recording import diagnostics_csv as diagnostics_csv
