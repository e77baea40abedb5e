"""Calibration file formats: anipose TOML (the native one), Pose2Sim TOML and OpenCV YAML.

Each format is one module with ``read(path) -> Rig`` and ``write(rig, path)``, registered by name
in :data:`FORMATS`. Readers convert to mm and the world → camera convention of DESIGN §3.
"""

from __future__ import annotations

from pathlib import Path

from mvbench.calibfiles import anipose, opencv_yaml, pose2sim
from mvbench.errors import InputError

FORMATS = {
    "anipose": anipose,
    "pose2sim": pose2sim,
    "opencv": opencv_yaml,
}


def detect_format(path: str | Path) -> str:
    """Guess a calibration file's format from its name and contents."""
    path = Path(path)
    if path.is_dir() or path.suffix.lower() in (".yml", ".yaml"):
        return "opencv"
    return "pose2sim" if pose2sim.looks_like(path) else "anipose"


_TOML_FORMATS = ("anipose", "pose2sim")


def read_rig(path: str | Path, format: str = "auto"):
    """Read a rig from ``path``; ``format`` is a key of :data:`FORMATS` or ``"auto"``.

    Units always come from the content (a Pose2Sim file is in metres whatever it is called). A
    forced TOML format that the content contradicts (``format="anipose"`` on Pose2Sim's variant, or
    the reverse) is an :class:`InputError`, never a silent reading in the wrong units.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "calibration file not found")
    fmt = detect_format(path) if format == "auto" else format
    if fmt not in FORMATS:
        raise InputError(None, f"unknown calibration format {fmt!r}; choose from {sorted(FORMATS)}")
    if format in _TOML_FORMATS and path.is_file() and detect_format(path) in _TOML_FORMATS:
        found = detect_format(path)
        if found != format:
            why = ("camera sections not named cam_N, or no [metadata] units and 4 distortion terms (metres)"
                   if found == "pose2sim" else "[cam_N] sections with [metadata] units or 5+ distortion terms")
            raise InputError(path, f"format {format!r} was asked for but the content is {found}'s ({why}); "
                                   f"read it with format='auto' or {found!r}")
    try:
        return FORMATS[fmt].read(path)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parse failure is reported as bad input
        raise InputError(path, f"cannot read {fmt} calibration: {exc}") from exc


def write_rig(rig, path: str | Path, format: str = "anipose") -> None:
    """Write ``rig`` to ``path`` atomically in ``format``."""
    if format not in FORMATS:
        raise InputError(None, f"unknown calibration format {format!r}; choose from {sorted(FORMATS)}")
    FORMATS[format].write(rig, Path(path))
