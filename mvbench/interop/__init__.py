"""Other tools' projects and files in and out: OpenPose / Pose2Sim JSON, Pose2Sim and anipose
projects, DeepLabCut 2D outputs (import), TRC / C3D / anipose-style CSV (export and ``trc:`` model
sources). The CLI's ``mvbench import`` and ``mvbench export`` are thin layers over these."""

from mvbench.interop.cohort_writer import ImportTarget as ImportTarget
from mvbench.interop.cohort_writer import write_imported as write_imported
from mvbench.interop.matching import match_cameras as match_cameras
from mvbench.interop.openpose import frame_number as frame_number
from mvbench.interop.openpose import read_openpose_folder as read_openpose_folder
