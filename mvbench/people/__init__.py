"""Several people per camera: which detection in each camera and frame is the subject.

Infant sessions have a caregiver in view, often larger, more central and more confidently
detected than the infant. Given every person a 2D model found in every camera, this package
decides which detections are the same body (per frame, across cameras), follows those bodies
over time, and picks the subject by a rule (the smallest person: the infant), so the reference
and the scores follow the infant. The full description, and how it relates to Pose2Sim's and
EasyMocap's association, is in ``docs/people.md``.

1. **Across cameras, per frame.** Each detection's joints (a body subset: head, shoulders,
   elbows, wrists, hips, knees, ankles; confidence ≥ 0.3) are undistorted with the full lens
   model. Two detections of different cameras agree by the mean of the best three quarters, over
   the joints both have, of their symmetric epipolar distances in pixels, each capped at
   ``cap_px`` (75 px), so a hand touching the other person, or a few wrong joints, cannot outvote
   the rest. Pairs are
   merged greedily, most agreeing first, into clusters with at most one detection per camera
   (average linkage: every known pair between two clusters must agree on average to within
   ``agree_px``, 25 px). Each cluster is triangulated (per joint, the confidence-weighted point
   nearest to its rays); a member whose reprojection error (the same trimmed mean) exceeds
   ``agree_px`` is dropped while
   more than two remain; a detection left alone joins the cluster whose 3D point it reprojects
   onto best, within ``agree_px``. A person seen by two cameras is a cluster of two; a camera
   that sees only the caregiver puts its one detection in the caregiver's cluster.
2. **Over time.** Each frame's clusters continue the live tracks (seen within ``max_gap_s``)
   whose last joints are nearest on average (greedy, cheapest first), gated at ``gate_mm`` +
   ``speed_mm_s`` · gap and by size; a cluster left over starts a track. Tracks that never
   coexist and agree in size within ``reid_tol`` are then joined (re-identification by body
   size: a person who left the view and came back).
3. **The subject.** Size is a height-like figure from the bone lengths (1.7 m times the median
   ratio of the person's bones to an adult's). ``smallest`` (the default: the infant),
   ``largest``, ``track:N`` or ``point:X,Y,Z`` (the track nearest a world point, mm). Where two
   people are too alike in size for a size rule, a warning names the recording and how to
   choose; of people too alike in size the one seen most is taken.

Compiled with numba; one frame of 8 cameras × 3 people costs a few tens of microseconds
(``benchmarks/association.py``).
"""

from pathlib import Path as _Path

from mvbench import lens as _lens
from mvbench.people import _kernels
from mvbench.people._body import match_joints as match_joints
from mvbench.people._identify import RULES as RULES
from mvbench.people._identify import AssociationParams as AssociationParams
from mvbench.people._identify import Identity as Identity
from mvbench.people._identify import SubjectRule as SubjectRule
from mvbench.people._identify import Track as Track
from mvbench.people._identify import associate as associate
from mvbench.people._identify import choose_subject as choose_subject
from mvbench.people._identify import identify as identify
from mvbench.people._identify import parse_subject as parse_subject
from mvbench.people._match import MatchCounts as MatchCounts
from mvbench.people._match import MatchParams as MatchParams
from mvbench.people._match import best_scoring as best_scoring
from mvbench.people._match import match_subject as match_subject
from mvbench.people._recording import needs_association as needs_association
from mvbench.people._recording import identity_meta as identity_meta
from mvbench.people._recording import on_frames as on_frames
from mvbench.people._recording import stack_people as stack_people
from mvbench.people._recording import select_subject as select_subject
from mvbench.people._recording import subject_detections as subject_detections
from mvbench.people._recording import subject_sets as subject_sets
from mvbench.triangulation._kernels import _undistort
from mvbench._numba_cache import refresh_if_sources_changed as _refresh

# the kernels link the lens model and the triangulation's undistortion: recompile when any changed
_refresh([_lens, _undistort, _kernels], _Path(__file__).parent / "__pycache__" / "sources.sha256")
