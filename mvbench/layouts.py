"""Keypoint layouts as data.

A layout is a small TOML file: ordered keypoint ``names``, optional ``markers`` (the names other
tools write, e.g. OpenPose's ``LShoulder``, aligned with ``keypoints``), left/right ``flip_pairs``,
``groups`` (``body``, ``face``, ``hands``, ``nonfacial``; each a list of names or
``{start = i, stop = j}``), optional ``aliases`` (other names → a keypoint name, for reading
other tools' files), ``openpose_parts`` (which OpenPose JSON arrays, concatenated, make the
layout; default ``["pose"]``) and ``bones`` (keypoint name pairs joined by a line in overlays: the
skeleton; the shipped layouts list their body's). Example of a user layout::

    name = "mouse4"
    keypoints = ["snout", "left_ear", "right_ear", "tail_base"]
    flip_pairs = [["left_ear", "right_ear"]]
    bones = [["snout", "left_ear"], ["snout", "right_ear"], ["snout", "tail_base"]]
    [groups]
    nonfacial = ["tail_base"]

Shipped: ``goliath308``, ``mhr70``, ``coco17``, ``body25``, ``body25b``, ``halpe26``,
``coco_wholebody133`` (``mvbench/layout_files/``). More come from the ``mvbench.layouts`` entry-point
group (an entry point loads to a :class:`Layout`, a TOML path, a mapping, a list of these, or a
callable returning one) and from a cohort's ``layouts/`` folder (:func:`use_cohort_layouts`, which
:func:`mvbench.cohort.load_cohort` and :func:`mvbench.cohort.read_session` call, so every command
sees them).

Named joint sets (``core11``, ``core13``, ``mhr70``, ``major12``, ``head5``, ``face238``) are defined by
keypoint *name*, so they resolve in any layout that has the joints; :func:`missing_joints` says
which joints of a set a layout lacks. Mapping between layouts is by name.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from mvbench.errors import InputError
from mvbench.layout_format import OPENPOSE_PARTS as OPENPOSE_PARTS
from mvbench.layout_format import Layout as Layout
from mvbench.layout_format import layout_from_dict as layout_from_dict
from mvbench.layout_format import layout_to_toml as layout_to_toml
from mvbench.layout_format import read_layout as read_layout

ENTRY_POINT_GROUP = "mvbench.layouts"
COHORT_LAYOUT_FOLDER = "layouts"
BUILTIN = ("goliath308", "mhr70", "coco17", "body25", "body25b", "halpe26", "coco_wholebody133")
# (region name, first index, count) for Goliath's face points 70–307 (names face_<region>_<i>).
FACE_REGIONS = [
    ("midline", 70, 8),
    ("right_eyebrow", 78, 9),
    ("left_eyebrow", 87, 9),
    ("left_upper_eye", 96, 24),
    ("right_upper_eye", 120, 24),
    ("left_lower_eye", 144, 17),
    ("right_lower_eye", 161, 17),
    ("nose", 178, 10),
    ("lips", 188, 32),
    ("left_ear", 220, 26),
    ("right_ear", 246, 26),
    ("left_iris", 272, 9),
    ("right_iris", 281, 9),
    ("left_pupil", 290, 9),
    ("right_pupil", 299, 9),
]


class _Registry(Mapping):
    """Layouts by name: the shipped ones, then entry points (loaded on first use), then whatever
    :func:`register_layout` adds."""

    def __init__(self) -> None:
        self._layouts: dict[str, Layout] = {}
        self._entry_points_loaded = False

    def _ensure(self) -> None:
        if not self._entry_points_loaded:
            self._entry_points_loaded = True
            _load_entry_points(self)

    def __getitem__(self, name: str) -> Layout:
        if name not in self._layouts:
            self._ensure()
        return self._layouts[name]

    def __contains__(self, name: object) -> bool:
        if name not in self._layouts:
            self._ensure()
        return name in self._layouts

    def __iter__(self) -> Iterator[str]:
        self._ensure()
        return iter(list(self._layouts))

    def __len__(self) -> int:
        self._ensure()
        return len(self._layouts)

    def add(self, layout: Layout, replace: bool = False) -> None:
        old = self._layouts.get(layout.name)
        if old is not None and not replace and old != layout:
            raise InputError(
                layout.path or None,
                f"layout {layout.name!r} is already defined differently ({old.path or 'in code'}); rename it",
            )
        self._layouts[layout.name] = layout


LAYOUTS = _Registry()


def register_layout(layout: Layout | str | Path, replace: bool = False) -> Layout:
    """Add a layout (or a layout TOML path) to :data:`LAYOUTS`.

    Re-registering an identical layout is a no-op; a different one under a taken name raises
    :class:`InputError` unless ``replace``.
    """
    lay = layout if isinstance(layout, Layout) else read_layout(layout)
    LAYOUTS.add(lay, replace=replace)
    return lay


def _load_entry_points(reg: _Registry) -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
            if callable(obj) and not isinstance(obj, (Layout, Mapping)):
                obj = obj()
        except Exception as exc:  # noqa: BLE001 - a broken plug-in is bad input, not a crash
            raise InputError(
                None, f"layout entry point {ep.name} ({ep.value}) failed to load: {type(exc).__name__}: {exc}"
            ) from None
        for item in obj if isinstance(obj, (list, tuple)) else [obj]:
            if isinstance(item, Layout):
                reg.add(item)
            elif isinstance(item, Mapping):
                reg.add(layout_from_dict(item, name=ep.name))
            else:  # a path or an importlib.resources Traversable
                reg.add(read_layout(Path(str(item))))


_COHORT_FOLDERS: dict[str, tuple] = {}


def use_cohort_layouts(cohort_root: str | Path) -> list[str]:
    """Register every ``*.toml`` of ``<cohort_root>/layouts/``; returns their names.

    Cheap to call repeatedly (a folder is re-read only when its files change).

    Raises:
        InputError: a file is not a valid layout or clashes with a layout of the same name.
    """
    folder = Path(cohort_root) / COHORT_LAYOUT_FOLDER
    if not folder.is_dir():
        return []
    files = sorted(folder.glob("*.toml"))
    stamp = tuple((f.name, f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    key = str(folder.resolve())
    if _COHORT_FOLDERS.get(key, (None,))[0] == stamp:
        return _COHORT_FOLDERS[key][1]
    names = [register_layout(f, replace=key in _COHORT_FOLDERS).name for f in files]
    _COHORT_FOLDERS[key] = (stamp, names)
    return names


def _load_builtin() -> None:
    folder = resources.files("mvbench") / "layout_files"
    for name in BUILTIN:
        with resources.as_file(folder / f"{name}.toml") as p:
            LAYOUTS.add(read_layout(p))


_load_builtin()

_MHR70 = list(LAYOUTS["mhr70"].keypoints)
_FACE238 = list(LAYOUTS["goliath308"].keypoints[70:])
_FINGERS = ["thumb", "forefinger", "middle_finger", "ring_finger", "pinky_finger"]

# Named sets, by keypoint name. ``body``/``face``/``nonfacial``/``fingers`` are the
# fallbacks for layouts that define no such group.
JOINT_SETS: dict[str, list[str]] = {
    "core11": [
        "neck",
        "left_shoulder",
        "right_shoulder",
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
        "left_knee",
        "right_knee",
        "left_ankle",
        "right_ankle",
    ],
    "major12": [
        "left_shoulder",
        "right_shoulder",
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
        "left_hip",
        "right_hip",
        "left_knee",
        "right_knee",
        "left_ankle",
        "right_ankle",
    ],
    "head5": ["nose", "left_eye", "right_eye", "left_ear", "right_ear"],
    "mhr70": list(_MHR70),
    "face238": list(_FACE238),
}
JOINT_SETS["core13"] = JOINT_SETS["core11"] + ["left_hip", "right_hip"]
JOINT_SETS["body"] = list(_MHR70)
JOINT_SETS["face"] = list(_FACE238)
JOINT_SETS["nonfacial"] = list(_MHR70)
JOINT_SETS["fingers"] = [n for n in _MHR70 if any(f in n for f in _FINGERS)]


def get_layout(layout: str | Layout) -> Layout:
    """Resolve a layout by name (or pass a :class:`Layout` through)."""
    if isinstance(layout, Layout):
        return layout
    try:
        return LAYOUTS[layout]
    except KeyError:
        raise KeyError(f"unknown keypoint layout {layout!r}; known: {sorted(LAYOUTS)}") from None


def _set_names(set_name: str, lay: Layout) -> list[str]:
    if set_name in lay.groups:
        return list(lay.groups[set_name])
    try:
        return JOINT_SETS[set_name]
    except KeyError:
        raise KeyError(f"unknown joint set {set_name!r}; known: {sorted(JOINT_SETS)}") from None


def joint_set(
    set_name: str, layout: str | Layout = "goliath308", strict: bool = False
) -> Int[np.ndarray, " n"]:
    """Indices in ``layout`` of the named joint set (names the layout lacks are dropped unless strict).

    A group the layout defines itself (``body``, ``face``, ``hands``, ``nonfacial``) wins over the
    name-based set of the same name; ``all`` is every keypoint.

    >>> joint_set("core11", "goliath308").tolist()
    [69, 5, 6, 7, 8, 62, 41, 11, 12, 13, 14]
    """
    lay = get_layout(layout)
    if set_name == "all":
        return np.arange(len(lay), dtype=np.int64)
    return lay.indices(_set_names(set_name, lay), strict=strict)


def missing_joints(set_name: str, *layouts: str | Layout) -> list[str]:
    """Joints of the named set that at least one of ``layouts`` lacks (``[]``: the set resolves fully).

    >>> missing_joints("core11", "coco17")
    ['neck']
    """
    lays = [get_layout(x) for x in layouts]
    names = JOINT_SETS.get(set_name) or _set_names(set_name, lays[0])
    return [n for n in names if any(n not in lay.index for lay in lays)]


def mapping(
    src: str | Layout, dst: str | Layout
) -> tuple[Int[np.ndarray, " shared"], Int[np.ndarray, " shared"]]:
    """Keypoints the two layouts share, by name: ``(src_idx, dst_idx)`` with
    ``dst_kpts[..., dst_idx, :] = src_kpts[..., src_idx, :]``."""
    s, d = get_layout(src), get_layout(dst)
    shared = [n for n in d.keypoints if n in s.index]
    return s.indices(shared), d.indices(shared)


def convert(
    keypoints: Float[np.ndarray, "*batch src_joints d"],
    src: str | Layout,
    dst: str | Layout,
    fill: float = np.nan,
) -> Float[np.ndarray, "*batch dst_joints d"]:
    """Re-index ``[..., J_src, D]`` keypoints into ``dst``'s layout; keypoints ``src`` lacks are ``fill``
    (NaN by default, so they count as missing, never as zero)."""
    s_idx, d_idx = mapping(src, dst)
    kp = np.asarray(keypoints)
    out = np.full(
        kp.shape[:-2] + (len(get_layout(dst)), kp.shape[-1]), fill, dtype=np.result_type(kp, np.float32)
    )
    out[..., d_idx, :] = kp[..., s_idx, :]
    return out
