"""Write imported keypoints, calibration and layout into a cohort (``docs/import.md``): keypoint sets
in either form, one person ``(T, J, 3)`` or several ``(T, P, J, 3)`` with ``person_id``, as the readers
made them."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import tomli_w

from mvbench import _atomic
from mvbench.calibfiles import read_rig, write_rig
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet, write_keypoints
from mvbench.layouts import (
    BUILTIN,
    COHORT_LAYOUT_FOLDER,
    get_layout,
    layout_to_toml,
    read_layout,
)

if TYPE_CHECKING:
    from mvbench.camera import Rig


@dataclasses.dataclass(frozen=True)
class ImportTarget:
    """Where one import writes: the cohort ``out``, the keypoint ``source`` name, the ``fps`` written
    to ``session.toml`` (None: the project's own, where it has one), and whether existing keypoint
    files are replaced (``overwrite``)."""

    out: Path
    source: str
    fps: float | None
    overwrite: bool = False


def write_layout_into(cohort: Path, layout_name: str) -> Path | None:
    """Copy a non-shipped layout into ``COHORT/layouts/`` so every command on the cohort sees it."""
    if layout_name in BUILTIN:
        return None
    lay = get_layout(layout_name)
    path = Path(cohort) / COHORT_LAYOUT_FOLDER / f"{lay.name}.toml"
    if path.exists():
        if read_layout(path) != lay:
            raise InputError(path, f"the cohort already has a different layout {lay.name!r}")
        return path
    _atomic.write_text(
        path, f"# keypoint layout {lay.name}, written by mvbench import\n" + layout_to_toml(lay)
    )
    return path


def write_imported(
    target: ImportTarget,
    subject: str,
    session: str,
    recording: str,
    rig: Rig,
    keypoints: dict[str, KeypointSet],
) -> Path:
    """Write one recording's keypoints (``{calibration camera name: KeypointSet}``) into
    ``<target.out>/<subject>/<session>/<recording>/keypoints/<target.source>/``, with the session's
    ``session.toml`` (``target.fps``, which must be set) and ``calibration.toml`` (mm) and the layout
    (when not a shipped one).

    An existing session is reused when its calibration and cameras agree; keypoint files that exist
    are kept unless ``target.overwrite``.

    Returns:
        The recording folder.

    Raises:
        InputError: the session exists with another calibration or other cameras, or files exist.
    """
    cohort, fps, source, overwrite = Path(target.out), target.fps, target.source, target.overwrite
    sess = cohort / subject / session
    rec = sess / recording
    cams = list(keypoints)
    rig = rig.subset(cams)
    for kp in keypoints.values():
        write_layout_into(cohort, kp.layout)
    toml = sess / "session.toml"
    if toml.exists():
        from mvbench.cohort import read_session

        old = read_session(sess)
        old_rig = read_rig(old.calibration_path)
        if old.cameras != cams or any(not _same_camera(old_rig[c], rig[c]) for c in cams):
            raise InputError(
                toml,
                "session exists with other cameras or another calibration; import into another --session",
            )
    else:
        write_rig(rig, sess / "calibration.toml")
        doc = {
            "subject": subject,
            "session": session,
            "fps": float(fps),
            "cameras": cams,
            "calibration": "calibration.toml",
        }
        _atomic.write_text(toml, "# written by mvbench import\n" + tomli_w.dumps(doc))
    folder = rec / "keypoints" / source
    clash = [c for c in cams if (folder / f"{c}.npz").exists()]
    if clash and not overwrite:
        raise InputError(
            folder, f"keypoint files exist for {', '.join(clash)}; pass --overwrite to replace them"
        )
    for cam, kp in keypoints.items():
        write_keypoints(folder / f"{cam}.npz", kp)
    return rec


def _same_camera(a, b) -> bool:
    import numpy as np

    return (
        a.size == b.size
        and np.allclose(a.K, b.K)
        and np.allclose(a.R, b.R, atol=1e-9)
        and np.allclose(a.t, b.t, atol=1e-6)
        and np.allclose(_pad(a.dist), _pad(b.dist))
    )


def _pad(d):
    from mvbench.lens import pad_dist

    return pad_dist(d)
