"""Robust, confidence-weighted multi-view triangulation (DESIGN §6) and its files."""

from mvbench.triangulation._io import read_triangulation as read_triangulation
from mvbench.triangulation._io import write_triangulation as write_triangulation
from mvbench.triangulation._triangulate import METHODS as METHODS
from mvbench.triangulation._triangulate import SOLVES as SOLVES
from mvbench.triangulation._triangulate import Triangulation as Triangulation
from mvbench.triangulation._triangulate import adaptive_sigma_px as adaptive_sigma_px
from mvbench.triangulation._triangulate import describe_method as describe_method
from mvbench.triangulation._triangulate import triangulate as triangulate
from mvbench.triangulation._triangulate import triangulate_weighted as triangulate_weighted
