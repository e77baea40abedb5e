"""Calibration file formats, one module each, registered by name in :data:`FORMATS`.

Each module has ``read(path, document) -> Rig`` and ``write(rig, path)`` (formats mvbench cannot
write raise :class:`~mvbench.errors.InputError` saying so); the document is the file as
:func:`read_rig` parsed it once to tell its format (the TOML table, the XML root; None for OpenCV's
YAML pair, which OpenCV reads), so no file is parsed twice. Readers convert to mm and the
world → camera convention of the OpenCV camera frame; ``docs/calibration.md`` describes every
format.

* ``anipose`` — anipose TOML, the native format (``[cam_N]`` sections ordered by N);
* ``pose2sim`` — Pose2Sim's TOML (camera-named sections, metres, 4 distortion terms);
* ``opencv`` (alias ``easymocap``) — EasyMocap's ``intri.yml`` + ``extri.yml``;
* ``qualisys`` — QTM's ``.qca.txt``; ``vicon`` — ``.xcp``; ``optitrack`` — Motive's ``.mcal``;
* ``caliscope`` — ``camera_array.toml``; ``freemocap`` — ``*_camera_calibration.toml`` (mm).

The format is read from the content (:func:`identify`), never from the file name alone, so a file
in the wrong format — or a file that is no calibration at all — is named by what it actually is.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from mvbench._toml import load_toml
from mvbench.calibfiles import (
    anipose,
    caliscope,
    freemocap,
    opencv_yaml,
    optitrack,
    pose2sim,
    qualisys,
    vicon,
)
from mvbench.calibfiles._xml import load_xml
from mvbench.camera import Rig
from mvbench.errors import InputError

FORMATS = {
    "anipose": anipose,
    "pose2sim": pose2sim,
    "opencv": opencv_yaml,
    "easymocap": opencv_yaml,
    "qualisys": qualisys,
    "vicon": vicon,
    "optitrack": optitrack,
    "caliscope": caliscope,
    "freemocap": freemocap,
}

#: what each format's file is, in the words of the tool that writes it
DESCRIPTIONS = {
    "anipose": "an anipose TOML calibration ([cam_N] sections)",
    "pose2sim": "a Pose2Sim TOML calibration (sections named after the cameras, metres)",
    "opencv": "an OpenCV/EasyMocap calibration (intri.yml + extri.yml)",
    "qualisys": "a Qualisys .qca.txt calibration",
    "vicon": "a Vicon .xcp calibration",
    "optitrack": "an OptiTrack Motive .mcal calibration",
    "caliscope": "a caliscope camera_array.toml",
    "freemocap": "a FreeMoCap camera calibration TOML (anipose sections, millimetres)",
}
_SAME = {"easymocap": "opencv"}
#: (format or None, what the file is, the parsed document its format's reader takes)
_Examined = tuple[str | None, str, Any]
PICKLE = "a Python pickle (OpenCap's calibrations are pickles: convert them with Pose2Sim first)"
KNOWN = (
    "anipose, Pose2Sim, EasyMocap/OpenCV, Qualisys, Vicon, OptiTrack, caliscope and FreeMoCap calibrations"
)


def _xml_format(path: Path) -> tuple[str | None, str, ET.Element | None]:
    try:
        root = load_xml(path)
    except InputError as exc:
        return None, f"an XML file that does not parse ({exc.problem})", None
    for name, mod in (("qualisys", qualisys), ("vicon", vicon), ("optitrack", optitrack)):
        if mod.looks_like(root):
            return name, DESCRIPTIONS[name], root
    what = f"an XML file whose root is <{root.tag}>, not a Qualisys, Vicon or OptiTrack calibration"
    return None, what, None


def _toml_format(path: Path) -> tuple[str | None, str, dict | None]:
    try:
        data = load_toml(path)
    except Exception as exc:  # noqa: BLE001 - any parse failure says what the file is
        return None, f"a file that is not valid TOML ({exc})", None
    for name in ("caliscope", "freemocap", "pose2sim"):
        if FORMATS[name].looks_like(data):
            return name, DESCRIPTIONS[name], data
    if any(anipose.SECTION.match(k) and isinstance(v, dict) for k, v in data.items()):
        return "anipose", DESCRIPTIONS["anipose"], data
    if any(k in data for k in ("pose", "triangulation", "personAssociation", "synchronization")):
        return None, "a Pose2Sim Config.toml (the project's settings, not its calibration)", None
    if "calibration" in data and any(k in data for k in ("project", "triangulation", "filter", "pipeline")):
        return None, "an anipose config.toml (the project's settings, not its calibration)", None
    if "subject" in data and "cameras" in data:
        return None, "an mvbench session.toml (its calibration is the file it names)", None
    return None, "a TOML file without camera sections", None


def _sniff_bytes(path: Path, head: bytes) -> _Examined | None:
    """What a binary (or XML / JSON / known text) file is, from its first bytes; None: look further."""
    text = head.lstrip()
    if (
        head[:2] in (b"\xff\xfe", b"\xfe\xff")
        or head[:3] == b"\xef\xbb\xbf"
        and head[3:4] == b"<"
        or text[:1] == b"<"
    ):
        return _xml_format(path)
    if head[:4] == b"PK\x03\x04":
        what = "a NumPy .npz archive (a keypoint file?)" if path.suffix == ".npz" else "a ZIP archive"
        return None, what, None
    if (
        head[4:8] == b"ftyp"
        or head[:4] == b"\x1a\x45\xdf\xa3"
        or head[:4] == b"RIFF"
        and head[8:12] == b"AVI "
    ):
        return None, "a video", None
    if head[:8] == b"\x89PNG\r\n\x1a\n" or head[:3] == b"\xff\xd8\xff":
        return None, "an image", None
    if len(head) > 1 and head[1] == 0x50 and path.suffix.lower() == ".c3d":
        return None, "a C3D motion file", None
    if head[:1] == b"\x80":
        return None, PICKLE, None
    if text.startswith(b"PathFileType"):
        return None, "a TRC marker file", None
    if text[:1] in (b"{", b"["):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError):
            return None  # "[section]": TOML
        if isinstance(doc, dict) and "people" in doc:
            return None, "an OpenPose keypoint JSON", None
        return None, "a JSON file (no calibration format mvbench reads is JSON)", None
    if text.startswith(b"%YAML"):
        return "opencv", DESCRIPTIONS["opencv"], None
    return None


def _examine(path: Path) -> _Examined:
    """``(format, description, document)``: the document is the file parsed (a TOML table, an XML
    root) for the format's reader, None for a folder, OpenCV's YAML (OpenCV reads it) or no calibration."""
    if path.is_dir():
        if (path / "intri.yml").is_file() and (path / "extri.yml").is_file():
            return "opencv", DESCRIPTIONS["opencv"], None
        if (path / "camera_array.toml").is_file():
            return "caliscope", DESCRIPTIONS["caliscope"], None
        return None, "a folder without intri.yml + extri.yml or camera_array.toml", None
    with open(path, "rb") as fh:
        head = fh.read(4096)
    found = _sniff_bytes(path, head)
    if found is not None:
        return found
    if path.suffix.lower() in (".yml", ".yaml"):
        return "opencv", DESCRIPTIONS["opencv"], None
    if b"\0" in head:
        return None, "a binary file of no known calibration format", None
    return _toml_format(path)


def identify(path: str | Path) -> tuple[str | None, str]:
    """What ``path`` holds: ``(format, description)``, format None when it is no calibration mvbench
    reads (the description then says what it is, e.g. "an OpenPose keypoint JSON")."""
    fmt, what, _ = _examine(Path(path))
    return fmt, what


def _refused(path: Path, what: str) -> InputError:
    return InputError(path, f"{what}, not a calibration (mvbench reads {KNOWN})")


def detect_format(path: str | Path) -> str:
    """The format of a calibration file (from its content).

    Raises:
        InputError: the file is no calibration mvbench reads, naming what it is.
    """
    fmt, what = identify(path)
    if fmt is None:
        raise _refused(path, what)
    return fmt


def read_rig(path: str | Path, format: str | None = None) -> Rig:
    """Read a rig from ``path`` (a file, or the folder of an OpenCV pair or a caliscope array).

    The file is parsed once: the document that tells its format is the one its reader converts.
    Units always come from the content or the format (a Pose2Sim file is in metres whatever it is
    called).

    Args:
        path: the calibration.
        format: a key of :data:`FORMATS` the content must be in; None: whichever it is.

    Raises:
        InputError: naming the file: missing, no calibration (saying what it is), invalid, or in
            another format than ``format`` (naming the one it is in: never a silent reading in
            the wrong units).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "calibration file not found")
    if format is not None and format not in FORMATS:
        raise InputError(None, f"unknown calibration format {format!r}; choose from {sorted(FORMATS)}")
    found, what, doc = _examine(path)
    if found == "caliscope" and path.is_dir():
        path = path / "camera_array.toml"
        found, what, doc = _examine(path)
    if found is None:
        raise _refused(path, what)
    if format is not None and _SAME.get(format, format) != found:
        raise InputError(
            path,
            f"format {format!r} was asked for but the content is {found}'s "
            f"({DESCRIPTIONS[found]}); read it without a format or with {found!r}",
        )
    try:
        return FORMATS[found].read(path, doc)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parse failure is reported as bad input
        raise InputError(path, f"cannot read {DESCRIPTIONS[found]}: {exc}") from exc


def write_rig(rig: Rig, path: str | Path, format: str = "anipose") -> None:
    """Write ``rig`` to ``path`` atomically in ``format`` (a key of :data:`FORMATS`; formats mvbench
    cannot write raise :class:`~mvbench.errors.InputError` saying so)."""
    if format not in FORMATS:
        raise InputError(None, f"unknown calibration format {format!r}; choose from {sorted(FORMATS)}")
    FORMATS[format].write(rig, Path(path))
