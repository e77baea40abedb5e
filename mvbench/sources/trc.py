"""``trc:PATTERN[:up=y][:layout=NAME][:units=m]``: another tool's 3D (a TRC file, or an anipose-style
3D CSV) as a model source, so Pose2Sim's, OpenCap's or anipose's 3D is scored beside any model.

``PATTERN`` names one file per recording: relative to the recording folder unless absolute, with
``{subject}``, ``{session}``, ``{recording}`` and ``{cohort}`` filled in and glob wildcards allowed
(e.g. ``trc:pose-3d/*.trc`` or ``trc:/data/p2s/{recording}/pose-3d/*.trc``); no file → the recording
has no output, several → an error. Options:

- ``up``: the file's axis convention (``z``: the rig's world frame; ``y``: Y-up as Pose2Sim writes
  TRCs, see :mod:`mvbench.interop.trc`). Default ``z``; Pose2Sim's TRCs need ``up=y``.
- ``layout``: the layout the markers are mapped into (by keypoint, marker or alias name, case
  insensitive); default: the shipped or registered layout sharing the most names with the file.
- ``units``: override the file's units (TRC ``Units``; CSV: mm).

For each camera the world points go through the rig (world → camera frame, mm) as
``keypoints_3d``; the 2D ``keypoints`` are their projections with confidence 0, so same-view PCK
and PA-MPJPE are scored while the multi-view metrics (reprojection error, GC), meaningless for a
projection of one 3D answer, have no gated detections and stay unscored.
"""

from __future__ import annotations

import glob
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, Int

from mvbench import _digest
from mvbench._digest import file_digest
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.sources.registry import register_source
from mvbench.sources.spec import Spec, parse_spec

if TYPE_CHECKING:
    from mvbench.cohort import Cohort, Recording


_FORM = "trc:PATTERN[:up=y][:layout=NAME][:units=m]"


def parse_trc_spec(spec: str | Spec) -> tuple[str, dict]:
    """``trc:PATTERN[:key=value...]`` (the text, or its parsed :class:`Spec`) → ``(PATTERN, options)``
    (a Windows drive letter stays in PATTERN).

    Raises:
        InputError: no pattern, an unknown option, or ``up`` other than ``y`` / ``z``.
    """
    if isinstance(spec, str):
        s = parse_spec(spec if spec.startswith("trc:") else f"trc:{spec}")
        text = spec
    else:
        s, text = spec, spec.text
    if not s.target:
        raise InputError(None, f"model spec {text!r} must be {_FORM}")
    s.check_options(("up", "layout", "units"))
    if s.options.get("up", "z") not in ("y", "z"):
        raise InputError(None, f"model spec {text!r}: up must be y or z")
    return s.target, dict(s.options)


def read_world_markers(
    path: Path,
    units: str | None = None,
) -> tuple[Float[np.ndarray, "frames markers 3"], list[str], Int[np.ndarray, " frames"]]:
    """``(points [T, M, 3] world mm in the file's axes, names, frame_index)`` of a TRC or 3D CSV."""
    from mvbench.interop.trc import read_trc, unit_scale

    if path.suffix.lower() == ".csv":
        from mvbench.interop.csv3d import read_csv3d

        pts, names, fi = read_csv3d(path)
        return pts / unit_scale(units or "mm", path), names, fi
    d = read_trc(path)
    return d.points / unit_scale(units or d.units, path), d.names, d.frame_index


def best_layout(names: list[str], path: Path | None = None) -> str:
    """The registered layout that maps the most of ``names`` (then: the most in the file's order,
    then the smallest)."""
    from mvbench.layouts import LAYOUTS

    def score(n):
        idx = [LAYOUTS[n].lookup[m.lower()] for m in names if m.lower() in LAYOUTS[n].lookup]
        in_order = sum(a < b for a, b in zip(idx, idx[1:]))  # ties (BODY_25 vs BODY_25B): the file's order
        return len(idx), in_order, -len(LAYOUTS[n])

    scores = {n: score(n) for n in LAYOUTS}
    best = max(sorted(scores), key=lambda n: scores[n])
    scores = {n: v[0] for n, v in scores.items()}
    if scores[best] == 0:
        raise InputError(path, f"no layout knows any of the markers {names[:6]}; pass :layout=NAME")
    return best


class TrcSource:
    """A model source reading 3D files (see the module docstring)."""

    def __init__(self, spec: str | Spec):
        self.spec = spec if isinstance(spec, str) else spec.text
        self.pattern, opts = parse_trc_spec(spec)
        self.up = opts.get("up", "z")
        self.layout = opts.get("layout")
        self.units = opts.get("units")
        self.name = "trc"
        self._cache: dict = {}

    def __repr__(self) -> str:
        return f"TrcSource({self.spec!r})"

    def file_for(self, recording) -> Path | None:
        pat = self.searched(recording)
        hits = sorted(glob.glob(pat))
        if len(hits) > 1:
            raise InputError(
                pat, f"matches {len(hits)} files for recording {recording.id}; make the pattern name one"
            )
        return Path(hits[0]) if hits else None

    def check_present(self, cohort: Cohort, recordings: list[Recording]) -> None:
        """:class:`~mvbench.errors.InputError` naming the pattern and a folder searched when it
        matches no file in any of ``recordings`` (the model would otherwise stay unscored)."""
        if not recordings or any(self.file_for(rec) is not None for rec in recordings):
            return
        where = "" if Path(self.pattern).is_absolute() else " (relative to each recording folder)"
        raise InputError(
            None,
            f"--model {self.spec}: the pattern {self.pattern!r}{where} matches no file in any of "
            f"the {len(recordings)} recording(s); searched e.g. {self.searched(recordings[0])}",
        )

    def searched(self, recording: Recording) -> str:
        """The path pattern looked for in ``recording`` (``{...}`` filled in, made absolute)."""
        s = recording.session
        pat = self.pattern.format(
            subject=s.subject, session=s.name, recording=recording.name, cohort=str(s.path.parent.parent)
        )
        return pat if Path(pat).is_absolute() else str(recording.path / pat)

    def _world(self, recording, path: Path):
        """``(points [T, J, 3] world mm in the layout, frame_index, layout)``, cached per file."""
        from mvbench.interop.trc import from_axes
        from mvbench.layouts import get_layout

        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
        if key not in self._cache:
            pts, names, fi = read_world_markers(path, self.units)
            lay = get_layout(self.layout or best_layout(names, path))
            out = np.full((len(fi), len(lay), 3), np.nan)
            for m, n in enumerate(names):
                j = lay.lookup.get(n.lower())
                if j is not None:
                    out[:, j] = pts[:, m]
            self._cache = {key: (from_axes(out, self.up), fi, lay.name)}
        return self._cache[key]

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]
    ) -> KeypointSet | None:
        from mvbench.layouts import use_cohort_layouts

        use_cohort_layouts(recording.session.cohort_root)  # a layout of the cohort's (also in workers)
        path = self.file_for(recording)
        if path is None:
            return None
        world, fi, layout = self._world(recording, path)
        pick = np.isin(fi, np.asarray(frame_index))
        cam = recording.session.rig()[camera]
        p3 = cam.world_to_camera(world[pick])
        with np.errstate(invalid="ignore", divide="ignore"):
            uv = cam.project(world[pick])
        uv[~(p3[..., 2] > 0)] = np.nan  # behind the camera: no projection
        kp = np.concatenate([uv, np.zeros(uv.shape[:-1] + (1,))], axis=-1)
        return KeypointSet(kp.astype(np.float32), fi[pick], layout, keypoints_3d=p3.astype(np.float32))

    def fingerprint(self, recording: Recording) -> str:
        path = self.file_for(recording)
        return _digest.key(self.spec, "|", "" if path is None else f"{path}:{file_digest(path)}")


@register_source("trc", form=_FORM)
def trc_source(spec: Spec) -> TrcSource:
    """``trc:PATTERN[...]`` → :class:`TrcSource`."""
    return TrcSource(spec)
