"""Keypoint layouts as data (DESIGN §5).

A layout is a small TOML file: ordered keypoint ``names``, optional ``markers`` (the names other
tools write, e.g. OpenPose's ``LShoulder``, aligned with ``keypoints``), left/right ``flip_pairs``,
``groups`` (``body``, ``face``, ``hands``, ``nonfacial``; each a list of names or
``{start = i, stop = j}``), optional ``aliases`` (other names → a keypoint name, for reading
other tools' files) and ``openpose_parts`` (which OpenPose JSON arrays, concatenated, make the
layout; default ``["pose"]``). Example of a user layout::

    name = "mouse4"
    keypoints = ["snout", "left_ear", "right_ear", "tail_base"]
    flip_pairs = [["left_ear", "right_ear"]]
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

import dataclasses
import functools
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

import numpy as np

from mvbench.calibfiles._toml import load_toml
from mvbench.errors import InputError

ENTRY_POINT_GROUP = "mvbench.layouts"
COHORT_LAYOUT_FOLDER = "layouts"
BUILTIN = ("goliath308", "mhr70", "coco17", "body25", "body25b", "halpe26", "coco_wholebody133")
OPENPOSE_PARTS = {"pose": "pose_keypoints_2d", "face": "face_keypoints_2d",
                  "hand_left": "hand_left_keypoints_2d", "hand_right": "hand_right_keypoints_2d"}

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


def _swap_side(name: str) -> str:
    for a, b in (("left", "right"), ("right", "left")):
        if a in name:
            return name.replace(a, b)
    return name


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """A keypoint layout.

    Attributes:
        name: layout id (``goliath308``, ``body25b``, a user's name).
        keypoints: keypoint names in index order.
        markers: names other tools use for the same keypoints (TRC/C3D marker names), or ``None``.
        flip_pairs: ``(left, right)`` name pairs; ``None`` derives them by swapping left/right in names.
        groups: ``{group: names}`` (``body``, ``face``, ``hands``, ``nonfacial``); absent groups fall
            back to the named sets of :data:`JOINT_SETS`.
        aliases: other names → keypoint name (read side only).
        openpose_parts: OpenPose JSON arrays that, concatenated, give the keypoints.
        path: where the layout was read from ("" for one built in code).
    """

    name: str
    keypoints: tuple[str, ...]
    markers: tuple[str, ...] | None = None
    flip_pairs: tuple[tuple[str, str], ...] | None = None
    groups: Mapping = dataclasses.field(default_factory=dict)
    aliases: Mapping = dataclasses.field(default_factory=dict)
    openpose_parts: tuple[str, ...] = ("pose",)
    path: str = ""

    def __post_init__(self):
        object.__setattr__(self, "keypoints", tuple(self.keypoints))
        where = self.path or None
        if len(set(self.keypoints)) != len(self.keypoints):
            dup = sorted({n for n in self.keypoints if self.keypoints.count(n) > 1})
            raise InputError(where, f"layout {self.name}: duplicate keypoint names {dup[:5]}")
        if self.markers is not None:
            object.__setattr__(self, "markers", tuple(self.markers))
            if len(self.markers) != len(self.keypoints):
                raise InputError(where, f"layout {self.name}: {len(self.markers)} markers for {len(self.keypoints)} keypoints")
        known = set(self.keypoints)
        if self.flip_pairs is not None:
            pairs = tuple((str(a), str(b)) for a, b in self.flip_pairs)
            bad = [n for p in pairs for n in p if n not in known]
            if bad:
                raise InputError(where, f"layout {self.name}: flip_pairs name unknown keypoints {bad[:5]}")
            object.__setattr__(self, "flip_pairs", pairs)
        for g, names in self.groups.items():
            bad = [n for n in names if n not in known]
            if bad:
                raise InputError(where, f"layout {self.name}: group {g} names unknown keypoints {bad[:5]}")
        bad = [p for p in self.openpose_parts if p not in OPENPOSE_PARTS]
        if bad:
            raise InputError(where, f"layout {self.name}: unknown openpose_parts {bad}; use {sorted(OPENPOSE_PARTS)}")

    def __len__(self) -> int:
        return len(self.keypoints)

    def __eq__(self, other):
        if not isinstance(other, Layout):
            return NotImplemented
        return (self.name, self.keypoints, self.markers, self.flip_permutation.tolist(), dict(self.groups),
                dict(self.aliases), self.openpose_parts) == (
                other.name, other.keypoints, other.markers, other.flip_permutation.tolist(), dict(other.groups),
                dict(other.aliases), other.openpose_parts)

    def __hash__(self):
        return hash((self.name, self.keypoints))

    @functools.cached_property
    def index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.keypoints)}

    @functools.cached_property
    def lookup(self) -> dict[str, int]:
        """Index by keypoint name, marker name or alias, case-insensitive (reading other tools' files)."""
        out = {}
        for table in ((self.aliases and {a: self.index[k] for a, k in self.aliases.items() if k in self.index}),
                      self.markers and {m: i for i, m in enumerate(self.markers)}, self.index):
            for k, i in (table or {}).items():
                out[k.lower()] = i
        return out

    @functools.cached_property
    def flip_permutation(self) -> np.ndarray:
        """``perm`` such that ``kpts[..., perm, :]`` is the left/right mirror's keypoints."""
        if self.flip_pairs is None:
            return np.array([self.index.get(_swap_side(n), i) for i, n in enumerate(self.keypoints)], dtype=np.int64)
        perm = np.arange(len(self), dtype=np.int64)
        for a, b in self.flip_pairs:
            perm[self.index[a]], perm[self.index[b]] = self.index[b], self.index[a]
        return perm

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Names to write in TRC/C3D files: ``markers`` when given, else the keypoint names."""
        return self.markers if self.markers is not None else self.keypoints

    def indices(self, names, strict: bool = True) -> np.ndarray:
        """Indices of ``names``; with ``strict=False`` names the layout lacks are skipped."""
        if strict:
            missing = [n for n in names if n not in self.index]
            if missing:
                raise KeyError(f"layout {self.name} has no keypoints {missing[:5]}{'…' if len(missing) > 5 else ''}")
        return np.array([self.index[n] for n in names if n in self.index], dtype=np.int64)

    def group(self, name: str) -> np.ndarray:
        """Indices of a named group or joint set present in this layout (``all`` = every keypoint)."""
        if name == "all":
            return np.arange(len(self), dtype=np.int64)
        return joint_set(name, self)


def layout_from_dict(data: Mapping, path: str | Path | None = None, name: str | None = None) -> Layout:
    """Build a :class:`Layout` from the TOML document's mapping (see the module docstring).

    Raises:
        InputError: a key is missing or malformed (naming ``path``).
    """
    where = str(path) if path else None
    nm = str(data.get("name") or name or (Path(path).stem if path else ""))
    kps = data.get("keypoints")
    if not nm or not isinstance(kps, list) or not kps or not all(isinstance(k, str) for k in kps):
        raise InputError(where, "a layout needs 'name' and a non-empty 'keypoints' list of strings")

    def names_of(g, spec):
        if isinstance(spec, Mapping):
            try:
                return tuple(kps[int(spec["start"]):int(spec["stop"])])
            except (KeyError, TypeError, ValueError):
                raise InputError(where, f"group {g}: a range is {{start = i, stop = j}}") from None
        if isinstance(spec, list) and all(isinstance(s, str) for s in spec):
            return tuple(spec)
        raise InputError(where, f"group {g} must be a list of keypoint names or {{start = i, stop = j}}")

    groups = {str(g): names_of(g, s) for g, s in dict(data.get("groups", {})).items()}
    pairs = data.get("flip_pairs")
    if pairs is not None and not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        raise InputError(where, "'flip_pairs' must be a list of [left, right] name pairs")
    return Layout(nm, tuple(kps), markers=data.get("markers"), flip_pairs=pairs, groups=groups,
                  aliases=dict(data.get("aliases", {})), openpose_parts=tuple(data.get("openpose_parts", ("pose",))),
                  path=where or "")


def read_layout(path: str | Path) -> Layout:
    """Read a layout TOML file; :class:`InputError` naming it when it is bad."""
    path = Path(path)
    try:
        data = load_toml(path)
    except FileNotFoundError:
        raise InputError(path, "layout file not found") from None
    except Exception as exc:  # noqa: BLE001 - any TOML parse failure
        raise InputError(path, f"invalid TOML ({exc})") from None
    return layout_from_dict(data, path)


def layout_to_toml(layout: Layout) -> str:
    """The TOML text of a layout (what :func:`read_layout` reads back)."""
    import tomli_w

    doc = {"name": layout.name, "keypoints": list(layout.keypoints)}
    if layout.markers is not None:
        doc["markers"] = list(layout.markers)
    if layout.flip_pairs is not None:
        doc["flip_pairs"] = [list(p) for p in layout.flip_pairs]
    if layout.openpose_parts != ("pose",):
        doc["openpose_parts"] = list(layout.openpose_parts)
    if layout.aliases:
        doc["aliases"] = dict(layout.aliases)
    if layout.groups:
        doc["groups"] = {g: list(n) for g, n in layout.groups.items()}
    return tomli_w.dumps(doc)


class _Registry(Mapping):
    """Layouts by name: the shipped ones, then entry points (loaded on first use), then whatever
    :func:`register_layout` adds."""

    def __init__(self):
        self._layouts: dict[str, Layout] = {}
        self._entry_points_loaded = False

    def _ensure(self):
        if not self._entry_points_loaded:
            self._entry_points_loaded = True
            _load_entry_points(self)

    def __getitem__(self, name):
        if name not in self._layouts:
            self._ensure()
        return self._layouts[name]

    def __contains__(self, name):
        if name not in self._layouts:
            self._ensure()
        return name in self._layouts

    def __iter__(self):
        self._ensure()
        return iter(list(self._layouts))

    def __len__(self):
        self._ensure()
        return len(self._layouts)

    def add(self, layout: Layout, replace: bool = False) -> None:
        old = self._layouts.get(layout.name)
        if old is not None and not replace and old != layout:
            raise InputError(layout.path or None, f"layout {layout.name!r} is already defined differently "
                                                  f"({old.path or 'in code'}); rename it")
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
            raise InputError(None, f"layout entry point {ep.name} ({ep.value}) failed to load: "
                                   f"{type(exc).__name__}: {exc}") from None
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

# Named sets, by keypoint name (DESIGN §5). ``body``/``face``/``nonfacial``/``fingers`` are the
# fallbacks for layouts that define no such group.
JOINT_SETS: dict[str, list[str]] = {
    "core11": ["neck", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
               "left_wrist", "right_wrist", "left_knee", "right_knee", "left_ankle", "right_ankle"],
    "major12": ["left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"],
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


def joint_set(set_name: str, layout: str | Layout = "goliath308", strict: bool = False) -> np.ndarray:
    """Indices in ``layout`` of the named joint set (names the layout lacks are dropped unless strict).

    A group the layout defines itself (``body``, ``face``, ``hands``, ``nonfacial``) wins over the
    name-based set of the same name.

    >>> joint_set("core11", "goliath308").tolist()
    [69, 5, 6, 7, 8, 62, 41, 11, 12, 13, 14]
    """
    lay = get_layout(layout)
    return lay.indices(_set_names(set_name, lay), strict=strict)


def missing_joints(set_name: str, *layouts: str | Layout) -> list[str]:
    """Joints of the named set that at least one of ``layouts`` lacks (``[]``: the set resolves fully).

    >>> missing_joints("core11", "coco17")
    ['neck']
    """
    lays = [get_layout(x) for x in layouts]
    names = JOINT_SETS.get(set_name) or _set_names(set_name, lays[0])
    return [n for n in names if any(n not in lay.index for lay in lays)]


def mapping(src: str | Layout, dst: str | Layout) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints the two layouts share, by name: ``(src_idx, dst_idx)`` with
    ``dst_kpts[..., dst_idx, :] = src_kpts[..., src_idx, :]``."""
    s, d = get_layout(src), get_layout(dst)
    shared = [n for n in d.keypoints if n in s.index]
    return s.indices(shared), d.indices(shared)


def convert(keypoints: np.ndarray, src: str | Layout, dst: str | Layout, fill=np.nan) -> np.ndarray:
    """Re-index ``[..., J_src, D]`` keypoints into ``dst``'s layout; keypoints ``src`` lacks are ``fill``
    (NaN by default, so they count as missing, never as zero)."""
    s_idx, d_idx = mapping(src, dst)
    kp = np.asarray(keypoints)
    out = np.full(kp.shape[:-2] + (len(get_layout(dst)), kp.shape[-1]), fill, dtype=np.result_type(kp, np.float32))
    out[..., d_idx, :] = kp[..., s_idx, :]
    return out
