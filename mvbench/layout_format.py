"""The :class:`Layout` type and its TOML file format (the format is described in
:mod:`mvbench.layouts`, which keeps the registry of named layouts and the joint sets)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Int

from mvbench._toml import read_toml
from mvbench.errors import InputError

OPENPOSE_PARTS = {
    "pose": "pose_keypoints_2d",
    "face": "face_keypoints_2d",
    "hand_left": "hand_left_keypoints_2d",
    "hand_right": "hand_right_keypoints_2d",
}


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
        bones: ``(a, b)`` name pairs joined by a line in drawings (the skeleton; empty: none).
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
    bones: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "keypoints", tuple(self.keypoints))
        where = self.path or None
        if len(set(self.keypoints)) != len(self.keypoints):
            dup = sorted({n for n in self.keypoints if self.keypoints.count(n) > 1})
            raise InputError(where, f"layout {self.name}: duplicate keypoint names {dup[:5]}")
        if self.markers is not None:
            object.__setattr__(self, "markers", tuple(self.markers))
            if len(self.markers) != len(self.keypoints):
                raise InputError(
                    where,
                    f"layout {self.name}: {len(self.markers)} markers for {len(self.keypoints)} keypoints",
                )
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
        bones = tuple((str(a), str(b)) for a, b in self.bones)
        bad = [n for bone in bones for n in bone if n not in known]
        if bad:
            raise InputError(where, f"layout {self.name}: bones name unknown keypoints {bad[:5]}")
        object.__setattr__(self, "bones", bones)
        bad = [p for p in self.openpose_parts if p not in OPENPOSE_PARTS]
        if bad:
            raise InputError(
                where, f"layout {self.name}: unknown openpose_parts {bad}; use {sorted(OPENPOSE_PARTS)}"
            )

    def __len__(self) -> int:
        return len(self.keypoints)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Layout):
            return NotImplemented
        return (
            self.name,
            self.keypoints,
            self.markers,
            self.flip_permutation.tolist(),
            dict(self.groups),
            dict(self.aliases),
            self.openpose_parts,
        ) == (
            other.name,
            other.keypoints,
            other.markers,
            other.flip_permutation.tolist(),
            dict(other.groups),
            dict(other.aliases),
            other.openpose_parts,
        )

    def __hash__(self) -> int:
        return hash((self.name, self.keypoints))

    @functools.cached_property
    def index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.keypoints)}

    @functools.cached_property
    def lookup(self) -> dict[str, int]:
        """Index by keypoint name, marker name or alias, case-insensitive (reading other tools' files)."""
        out = {}
        for table in (
            (self.aliases and {a: self.index[k] for a, k in self.aliases.items() if k in self.index}),
            self.markers and {m: i for i, m in enumerate(self.markers)},
            self.index,
        ):
            for k, i in (table or {}).items():
                out[k.lower()] = i
        return out

    @functools.cached_property
    def flip_permutation(self) -> Int[np.ndarray, " keypoints"]:
        """``perm`` such that ``kpts[..., perm, :]`` is the left/right mirror's keypoints."""
        if self.flip_pairs is None:
            return np.array(
                [self.index.get(_swap_side(n), i) for i, n in enumerate(self.keypoints)], dtype=np.int64
            )
        perm = np.arange(len(self), dtype=np.int64)
        for a, b in self.flip_pairs:
            perm[self.index[a]], perm[self.index[b]] = self.index[b], self.index[a]
        return perm

    @functools.cached_property
    def bone_indices(self) -> Int[np.ndarray, "bones 2"]:
        """``[B, 2]`` keypoint indices of :attr:`bones` (int64; ``[0, 2]`` when there are none)."""
        return np.array([[self.index[a], self.index[b]] for a, b in self.bones], dtype=np.int64).reshape(
            -1, 2
        )

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Names to write in TRC/C3D files: ``markers`` when given, else the keypoint names."""
        return self.markers if self.markers is not None else self.keypoints

    def indices(self, names: Sequence[str], strict: bool = True) -> Int[np.ndarray, " n"]:
        """Indices of ``names``; with ``strict=False`` names the layout lacks are skipped."""
        if strict:
            missing = [n for n in names if n not in self.index]
            if missing:
                raise KeyError(
                    f"layout {self.name} has no keypoints {missing[:5]}{'…' if len(missing) > 5 else ''}"
                )
        return np.array([self.index[n] for n in names if n in self.index], dtype=np.int64)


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
                return tuple(kps[int(spec["start"]) : int(spec["stop"])])
            except (KeyError, TypeError, ValueError):
                raise InputError(where, f"group {g}: a range is {{start = i, stop = j}}") from None
        if isinstance(spec, list) and all(isinstance(s, str) for s in spec):
            return tuple(spec)
        raise InputError(where, f"group {g} must be a list of keypoint names or {{start = i, stop = j}}")

    groups = {str(g): names_of(g, s) for g, s in dict(data.get("groups", {})).items()}
    pairs = data.get("flip_pairs")
    if pairs is not None and not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        raise InputError(where, "'flip_pairs' must be a list of [left, right] name pairs")
    bones = data.get("bones", [])
    if not isinstance(bones, list) or not all(isinstance(b, list) and len(b) == 2 for b in bones):
        raise InputError(where, "'bones' must be a list of [a, b] keypoint name pairs")
    return Layout(
        nm,
        tuple(kps),
        markers=data.get("markers"),
        flip_pairs=pairs,
        groups=groups,
        aliases=dict(data.get("aliases", {})),
        openpose_parts=tuple(data.get("openpose_parts", ("pose",))),
        path=where or "",
        bones=tuple(tuple(b) for b in bones),
    )


def read_layout(path: str | Path) -> Layout:
    """Read a layout TOML file; :class:`InputError` naming it when it is bad."""
    path = Path(path)
    data = read_toml(path, "layout file")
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
    if layout.bones:
        doc["bones"] = [list(b) for b in layout.bones]
    if layout.aliases:
        doc["aliases"] = dict(layout.aliases)
    if layout.groups:
        doc["groups"] = {g: list(n) for g, n in layout.groups.items()}
    return tomli_w.dumps(doc)
