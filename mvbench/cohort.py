"""A cohort on disk (``docs/formats.md``): subjects → sessions → recordings → keypoint sources per camera.

```
COHORT/<subject>/<session>/session.toml   # subject, session, date, fps, cameras, calibration
COHORT/<subject>/<session>/calibration.toml
COHORT/<subject>/<session>/<recording>/keypoints/<source>/<camera>.npz
COHORT/layouts/<name>.toml                 # optional: the cohort's own keypoint layouts
```

Loading is lazy: :func:`load_cohort` reads the ``session.toml`` files and lists what exists;
keypoint files are opened by :meth:`Recording.load`. :func:`validate_cohort` opens everything and
returns one :class:`Problem` per fault (never stops at the first).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Int

from mvbench import validation
from mvbench._toml import read_toml
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet, read_keypoints
from mvbench.layouts import use_cohort_layouts

if TYPE_CHECKING:
    from mvbench.camera import Rig

GROUND_TRUTH_FILE = "ground_truth.npz"  # written by `mvbench synth` beside each recording
INDEX_FILE = "cohort.toml"  # optional: heldout = [...], train = [...] (the subjects the study expects)


@functools.lru_cache(maxsize=48)
def _read_scored(path: str, stamp: tuple, frames: bytes | None, stride: int | None) -> KeypointSet:
    """One memoised selective read (``stamp``: size, mtime, inode, so a changed file is re-read)."""
    kp = read_keypoints(
        path, frames=None if frames is None else np.frombuffer(frames, dtype=np.int64), stride=stride
    )
    for a in (kp.keypoints, kp.frame_index, kp.keypoints_3d, kp.bbox):
        if a is not None:
            a.setflags(write=False)
    return kp


@dataclasses.dataclass
class Recording:
    name: str
    path: Path
    # the back-reference is left out of == and repr: Session compares its recordings, and
    # comparing through both directions recursed forever
    session: "Session" = dataclasses.field(compare=False, repr=False)

    @property
    def id(self) -> str:
        """``subject/session/recording``."""
        return f"{self.session.subject}/{self.session.name}/{self.name}"

    def sources(self) -> list[str]:
        d = self.path / "keypoints"
        return sorted(p.name for p in d.iterdir() if p.is_dir()) if d.is_dir() else []

    def keypoint_path(self, source: str, camera: str) -> Path:
        return self.path / "keypoints" / source / f"{camera}.npz"

    def video_path(self, camera: str) -> Path:
        return self.path / "videos" / f"{camera}.mp4"

    def load(
        self, source: str, camera: str, frames: Int[np.ndarray, " n"] | None = None, stride: int | None = None
    ) -> KeypointSet:
        """Read one camera's keypoints of ``source``; :class:`InputError` naming the file if bad.

        ``frames`` / ``stride``: only those frames (see :func:`mvbench.keypoints.read_keypoints`).
        Such reads of the scored frames are memoised per process while the file is unchanged
        (the harness asks for the reference's files for the 3D reference, for PCK and as a model);
        their arrays are read-only.
        """
        use_cohort_layouts(self.session.cohort_root)  # also in worker processes that got this by pickle
        path = self.keypoint_path(source, camera)
        if frames is None and stride is None:
            return read_keypoints(path)
        try:
            st = path.stat()
        except OSError:
            return read_keypoints(path, frames=frames, stride=stride)  # reports the missing file
        chosen = None if frames is None else np.asarray(frames, dtype=np.int64).tobytes()
        # ctime too: a rewrite that keeps size and restores mtime (cp -p, rsync -t, os.utime) still moves it
        return _read_scored(
            str(path), (st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns), chosen, stride
        )

    @property
    def ground_truth_path(self) -> Path:
        return self.path / GROUND_TRUTH_FILE


@dataclasses.dataclass
class Session:
    subject: str
    name: str
    path: Path
    date: _dt.date | None
    fps: float
    cameras: list[str]
    calibration: str
    recordings: list[Recording] = dataclasses.field(default_factory=list)
    role: str = ""  # optional session.toml key; the synthetic cohort writes "heldout" or "train"
    subject_rule: str | None = (
        None  # optional [people] subject = "smallest" | "largest" | "track:N" | "point:X,Y,Z"
    )
    listed: tuple[str, ...] | None = None  # optional recordings = [...]: the recordings the session must have
    _rig_cache: tuple = dataclasses.field(
        default=(), compare=False, repr=False
    )  # ((mtime_ns, size, ino, ctime_ns), rig)

    @property
    def cohort_root(self) -> Path:
        """``COHORT`` of ``COHORT/<subject>/<session>`` (where a ``layouts/`` folder may be)."""
        return self.path.parent.parent

    @property
    def calibration_path(self) -> Path:
        return self.path / self.calibration

    def rig(self) -> Rig:
        """The session's calibration as a :class:`mvbench.Rig`, in the order of ``cameras``.

        Read once per session and reused while the file is unchanged (callers ask per recording
        and per camera).
        """
        from mvbench.calibfiles import read_rig

        try:
            st = self.calibration_path.stat()
            stamp = (st.st_mtime_ns, st.st_size, st.st_ino, st.st_ctime_ns)  # as the keypoint reads' key
        except OSError:
            stamp = None
        if stamp is not None and self._rig_cache and self._rig_cache[0] == stamp:
            return self._rig_cache[1]
        rig = read_rig(self.calibration_path)
        missing = [c for c in self.cameras if c not in rig.names]
        if missing:
            raise InputError(
                self.calibration_path,
                f"calibration lacks camera(s) {', '.join(missing)} listed in session.toml",
            )
        validation.check_rig_triangulable(rig.subset(self.cameras), self.calibration_path)
        self._rig_cache = (stamp, rig.subset(self.cameras))
        return self._rig_cache[1]


@dataclasses.dataclass
class Subject:
    name: str
    sessions: list[Session] = dataclasses.field(default_factory=list)

    @property
    def recordings(self) -> list[Recording]:
        """All recordings in study order: by session date, then session name, then recording name."""
        return [r for s in self.sessions for r in s.recordings]

    @property
    def earliest_recording(self) -> Recording | None:
        recs = self.recordings
        return recs[0] if recs else None


@dataclasses.dataclass
class Cohort:
    path: Path
    subjects: list[Subject]
    heldout: tuple[str, ...] | None = None  # cohort.toml's heldout = [...], when it has one

    @property
    def recordings(self) -> list[Recording]:
        return [r for s in self.subjects for r in s.recordings]

    @property
    def sessions(self) -> list[Session]:
        return [s for subj in self.subjects for s in subj.sessions]

    def subject(self, name: str) -> Subject:
        for s in self.subjects:
            if s.name == name:
                return s
        raise KeyError(name)


def read_session(path: Path) -> Session:
    """Parse ``<session>/session.toml``; :class:`InputError` naming it on any problem."""
    toml_path = path / "session.toml"
    use_cohort_layouts(path.parent.parent)
    data = read_toml(toml_path, "session.toml")
    missing = [k for k in ("cameras",) if k not in data]
    if missing:
        raise InputError(toml_path, f"missing key(s) {', '.join(missing)}")
    validation.check_session_fields(data, toml_path)
    cams = data["cameras"]
    date = data.get("date")
    if isinstance(date, str):
        try:
            date = _dt.date.fromisoformat(date[:10])
        except ValueError:
            raise InputError(toml_path, f"'date' is not ISO 8601: {date!r}") from None
    elif isinstance(date, _dt.datetime):
        date = date.date()
    session = Session(
        subject=str(data.get("subject", path.parent.name)),
        name=str(data.get("session", path.name)),
        path=path,
        date=date,
        fps=float(data.get("fps", 30.0)),
        cameras=list(cams),
        calibration=str(data.get("calibration", "calibration.toml")),
        role=str(data.get("role", "")),
        subject_rule=_subject_rule(data, toml_path),
        listed=_names_list(data, "recordings", "recording", toml_path),
    )
    recs = sorted(
        p for p in path.iterdir() if p.is_dir() and ((p / "keypoints").is_dir() or (p / "videos").is_dir())
    )
    session.recordings = [Recording(p.name, p, session) for p in recs]
    return session


def _names_list(data: dict, key: str, kind: str, toml_path: Path) -> tuple[str, ...] | None:
    """An optional list of plain names (``recordings = ["rec01", ...]``), checked."""
    if key not in data:
        return None
    names = data[key]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError(
            toml_path, f"'{key}' must be a list of {kind} names, e.g. [\"rec01\"], got {names!r}"
        )
    for n in names:
        validation.check_name(kind, n, toml_path)
    return tuple(names)


def _subject_rule(data: dict, toml_path: Path) -> str | None:
    """``[people] subject`` of a session.toml, checked (the rule that picks the subject among
    several people; absent: the command's default)."""
    people = data.get("people")
    if people is None:
        return None
    if not isinstance(people, dict):
        raise InputError(toml_path, '[people] must be a table, e.g. [people] subject = "smallest"')
    unknown = sorted(set(people) - {"subject"})
    if unknown:
        raise InputError(toml_path, f"[people] has unknown key(s) {', '.join(unknown)} (known: subject)")
    if "subject" not in people:
        return None
    from mvbench.people import parse_subject

    return str(parse_subject(people["subject"], f"{toml_path} [people] subject"))


def resolve_recordings(path: str | Path) -> tuple[Session, list[Recording]]:
    """``(session, [recordings])`` for a session folder (all its recordings) or a recording folder
    inside one (that recording); :class:`InputError` naming the path otherwise."""
    path = Path(path).resolve()
    if not path.is_dir():
        raise InputError(path, "not a directory")
    if (path / "session.toml").exists():
        session = read_session(path)
        return session, session.recordings
    if (path.parent / "session.toml").exists():
        session = read_session(path.parent)
        recs = [r for r in session.recordings if r.path.resolve() == path]
        if not recs:
            raise InputError(path, "recording has no keypoints/ or videos/ folder")
        return session, recs
    raise InputError(path, "neither a session (no session.toml) nor a recording inside one")


def load_cohort(path: str | Path, tree_problems: list | None = None) -> Cohort:
    """Index a cohort directory (no keypoint file is opened).

    Args:
        path: the cohort directory.
        tree_problems: if given, structural faults of the tree (a session folder without
            session.toml, two sessions claiming one subject/session) are appended to it as
            :class:`Problem` instead of raised (``mvbench validate`` lists them all).

    Raises:
        InputError: the directory does not exist, holds no session, a session.toml is bad, or
            (without ``tree_problems``) the tree has a structural fault.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(root, "cohort directory not found")
    found = [read_session(toml_path.parent) for toml_path in sorted(root.glob("*/*/session.toml"))]
    faults = [Problem(p, text) for p, text in validation.cohort_tree_problems(root, found)]
    if faults and tree_problems is None:
        more = f" ({len(faults) - 1} more: run mvbench validate)" if len(faults) > 1 else ""
        raise InputError(faults[0].path, faults[0].problem + more)
    if tree_problems is not None:
        tree_problems.extend(faults)
    by_subject: dict[str, list[Session]] = {}
    for s in found:
        by_subject.setdefault(s.subject, []).append(s)
    if not by_subject:
        raise InputError(root, "no <subject>/<session>/session.toml found")
    subjects = []
    for name in sorted(by_subject):
        sessions = sorted(by_subject[name], key=lambda s: (s.date or _dt.date.min, s.name))
        subjects.append(Subject(name, sessions))
    return Cohort(root, subjects, heldout=_heldout(root / INDEX_FILE))


def _heldout(index: Path) -> tuple[str, ...] | None:
    """``heldout`` of a cohort's ``cohort.toml`` (None without the file or the key)."""
    if not index.is_file():
        return None
    data = read_toml(index, "cohort.toml")
    return _names_list(data, "heldout", "subject", index)


@dataclasses.dataclass(frozen=True)
class Problem:
    """One validation problem: the file at fault and what is wrong."""

    path: str
    problem: str

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"


def validate_cohort(cohort: Cohort, sources: list[str] | None = None) -> list[Problem]:
    """Check every session and keypoint file; one :class:`Problem` per fault.

    Checks: the recordings a session.toml lists (``recordings``) and the held-out subjects the
    cohort's cohort.toml lists (``heldout``) exist with data; calibration file present and readable and holding the session's cameras; every camera of
    session.toml has a file in every source folder of each recording; keypoint files readable with
    valid contents (:mod:`mvbench.validation`: dtypes, layout, shapes, increasing integer frame_index,
    confidence in [0, 1] and finite on finite points); one layout per source within a recording; no
    camera whose frames share none with the other cameras'. Tree faults (a session folder without
    session.toml, duplicate subject/session claims, unsafe names) are found by :func:`load_cohort`.
    """
    problems: list[Problem] = [
        Problem(str(path), text) for path, text, _ in validation.listed_but_missing(cohort)
    ]
    for session in cohort.sessions:
        try:
            session.rig()
        except InputError as exc:
            problems.append(Problem(exc.path or str(session.calibration_path), exc.problem))
        for rec in session.recordings:
            for source in sources or rec.sources():
                layouts, frames = {}, {}
                for cam in session.cameras:
                    p = rec.keypoint_path(source, cam)
                    if not p.exists():
                        problems.append(
                            Problem(
                                str(p),
                                f"camera {cam} is listed in session.toml but has no {source} keypoint file",
                            )
                        )
                        continue
                    try:
                        kp = read_keypoints(p)
                    except InputError as exc:
                        problems.append(Problem(exc.path, exc.problem))
                        continue
                    layouts[cam] = kp.layout
                    frames[cam] = kp.frame_index
                names = list(frames)
                for i in validation.disjoint_cameras([frames[c] for c in names]):
                    problems.append(
                        Problem(
                            str(rec.keypoint_path(source, names[i])),
                            "'frame_index' shares no frame with any other camera (a shifted or "
                            "re-numbered file?): it cannot be triangulated; fix its frame numbers",
                        )
                    )
                if len(set(layouts.values())) > 1:
                    problems.append(
                        Problem(
                            str(rec.path / "keypoints" / source), f"layout mismatch across cameras: {layouts}"
                        )
                    )
    return problems
