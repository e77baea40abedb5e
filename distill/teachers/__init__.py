"""Teacher sources: pseudo-labels per crop (interface in :mod:`distill.teachers.base`)."""

from distill.teachers.base import Teacher as Teacher
from distill.teachers.base import TeacherLabel as TeacherLabel
from distill.teachers.cached import CachedTeacher as CachedTeacher
from distill.teachers.cached import dump_teacher as dump_teacher
from distill.teachers.cached import write_label as write_label
from distill.teachers.callable import CallableTeacher as CallableTeacher
from distill.teachers.synthetic import SyntheticTeacher as SyntheticTeacher
