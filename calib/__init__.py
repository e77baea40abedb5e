"""Rig calibration from ChArUco and checkerboard footage (``mvbench calibrate``, docs/calibration.md).

The public surface, one name per line.
"""

from calib.api import CalibrationParams as CalibrationParams
from calib.api import calibrate as calibrate
from calib.boards import Board as Board
from calib.boards import parse_board as parse_board
from calib.bundle import BundleParams as BundleParams
from calib.bundle import RigEstimate as RigEstimate
from calib.bundle import bundle_adjust as bundle_adjust
from calib.charuco import CharucoBoard as CharucoBoard
from calib.checkerboard import Checkerboard as Checkerboard
from calib.compare import compare_calibrations as compare_calibrations
from calib.compare import compare_rigs as compare_rigs
from calib.detect import Detections as Detections
from calib.detect import detect_all as detect_all
from calib.frames import FrameSource as FrameSource
from calib.report import CalibrationReport as CalibrationReport
from calib.report import CameraReport as CameraReport
