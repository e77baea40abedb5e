"""XML reading shared by the motion-capture calibration formats (Qualisys, Vicon, OptiTrack)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mvbench.camera import Rig
from mvbench.errors import InputError


def load_xml(path: Path) -> ET.Element:
    """The root element (the encoding, UTF-8 or UTF-16 as Motive writes, comes from the file itself)."""
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(path, f"invalid XML ({exc})") from None


def numbers(el: ET.Element, name: str, path: Path, count: int | None = None, what: str = "") -> np.ndarray:
    """Attribute ``name`` of ``el`` as floats (space-separated), ``count`` of them when given."""
    raw = el.get(name)
    where = what or el.tag
    if raw is None:
        raise InputError(path, f"{where} lacks the {name} attribute")
    try:
        vals = np.array([float(v) for v in raw.split()], np.float64)
    except ValueError:
        raise InputError(path, f"{where} {name}={raw!r} is not a number") from None
    if count is not None and vals.size != count:
        raise InputError(path, f"{where} {name} must hold {count} number(s), got {raw!r}")
    if not np.all(np.isfinite(vals)):
        raise InputError(path, f"{where} {name} holds NaN or infinite values: {raw!r}")
    return vals


def number(el: ET.Element, name: str, path: Path, what: str = "", default: float | None = None) -> float:
    """Attribute ``name`` as one float (``default`` when it is absent and a default is given)."""
    if default is not None and el.get(name) is None:
        return float(default)
    return float(numbers(el, name, path, 1, what)[0])


def converted_rig(cameras: list, path: Path, source: str, file_units: str):
    """The rig of a converted file: cameras in natural order of their names, each checked, the rig's
    scale checked against the units the file was in (``file_units``); metadata says the source."""
    from mvbench import validation
    from mvbench.interop.matching import natural_key

    cameras = sorted(cameras, key=lambda cam: natural_key(cam.name))
    for cam in cameras:
        validation.check_camera(cam, path)
    rig = Rig(cameras, metadata={"units": "mm", "converted_from": source})
    validation.check_rig_scale(rig, file_units, path)
    return rig


def write_xml(root: ET.Element, path: Path, encoding: str = "ascii") -> None:
    """``root`` written atomically with an XML declaration, indented."""
    from mvbench import _atomic

    ET.indent(root)
    with _atomic.atomic_path(path) as tmp:
        ET.ElementTree(root).write(tmp, encoding=encoding, xml_declaration=True)
