"""The trainer's configuration: one TOML file naming every weight and threshold of the method.

Every field has a default (the published values where the paper gives one), so a config file
only states what it changes. The sections' types (:mod:`distill.config_sections`) are pydantic
dataclasses: unknown sections or keys, wrong types and out-of-range values are rejected with
:class:`~mvbench.errors.InputError` naming the file and the key::

    [data]
    cohort = "cohort"            # relative paths resolve against the config file's folder
    teacher = "synthetic"        # synthetic | cached:DIR | module:pkg.mod:factory
    features = "synthetic"       # synthetic | cached:DIR | module:pkg.mod:factory
    crop_hw = [64, 48]

    [optim]
    lr = 2e-5
    steps = 20000

See :func:`dump_config` for a file with every key at its value, :func:`distill.demo.demo_config`
for the demo's settings.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import pydantic
from pydantic import Field, StrictStr

from distill.config_sections import (
    SECTION,
    SECTIONS,
    DataConfig,
    FeatureConfig,
    GateConfig,
    LoaderConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
    TeacherConfig,
    TrainConfig,
)
from mvbench.errors import InputError


@pydantic.dataclasses.dataclass(frozen=True, config=SECTION)
class Config:
    """The whole trainer configuration (one attribute per TOML section)."""

    model: ModelConfig = Field(default_factory=ModelConfig)
    data: DataConfig = Field(default_factory=DataConfig)
    loader: LoaderConfig = Field(default_factory=LoaderConfig)
    gate: GateConfig = Field(default_factory=GateConfig)
    loss: LossConfig = Field(default_factory=LossConfig)
    optim: OptimConfig = Field(default_factory=OptimConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)
    features: FeatureConfig = Field(default_factory=FeatureConfig)
    teacher: TeacherConfig = Field(default_factory=TeacherConfig)
    base_dir: StrictStr = ""  # folder relative paths resolve against (not a TOML key)

    def resolve(self, p: str) -> Path:
        """A path from the config, relative to the config file's folder."""
        path = Path(os.path.expanduser(p))
        return path if path.is_absolute() or not self.base_dir else Path(self.base_dir) / path

    def absolute(self) -> "Config":
        """A copy whose cohort and ``cached:DIR`` paths are absolute (what a checkpoint stores)."""
        d = self.to_dict()
        if d["data"]["cohort"]:
            d["data"]["cohort"] = str(self.resolve(d["data"]["cohort"]).resolve())
        for key in ("teacher", "features"):
            spec = d["data"][key]
            if spec.startswith("cached:"):
                d["data"][key] = "cached:" + str(self.resolve(spec.split(":", 1)[1]).resolve())
        for key, kind in (("body", "mhr"), ("head", "sam3dbody")):
            spec = d["model"][key]
            if spec.startswith(kind + ":"):
                d["model"][key] = kind + ":" + str(self.resolve(spec.split(":", 1)[1]).resolve())
        return config_from_dict(d, path=None, base_dir=self.base_dir)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """``{section: {key: value}}`` with TOML's types (tuples as lists); ``base_dir`` left out."""
        return {name: _plain(dataclasses.asdict(getattr(self, name))) for name in SECTIONS}

    def replace(self, **sections: dict[str, Any]) -> "Config":
        """A copy with some fields changed, e.g. ``cfg.replace(optim={"steps": 10})``."""
        d = self.to_dict()
        for sec, vals in sections.items():
            d[sec].update(vals)
        return config_from_dict(d, path=None, base_dir=self.base_dir)

    @pydantic.model_validator(mode="after")
    def _sections_agree(self) -> "Config":
        m = self.model
        if (m.body == "procedural") != (m.head == "fitted"):
            raise ValueError(
                "model.body = 'mhr:…' goes with model.head = 'sam3dbody:CKPT' (SAM 3D Body's head drives "
                "MHR), and the procedural body with the fitted head"
            )
        if m.camera_centre != "auto" and m.head == "fitted":
            raise ValueError(
                f"model.camera_centre = {m.camera_centre!r} is the centre of SAM 3D Body's camera "
                "head (model.head = 'sam3dbody:CKPT'); the fitted head has no camera of its own"
            )
        if m.body != "procedural" and self.data.features == "synthetic":
            raise ValueError(
                "data.features = 'synthetic' encodes procedural-rig parameters; with model.body = "
                "'mhr:…' use cached:DIR or module:… pose tokens (e.g. distill.features.sam3dbody)"
            )
        return self


def _plain(value: Any) -> Any:
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


_ADAPTER = pydantic.TypeAdapter(Config)


def config_from_dict(
    data: dict[str, Any], path: str | os.PathLike | None = None, base_dir: str = ""
) -> Config:
    """Build and validate a :class:`Config` from a nested dict (as read from TOML).

    Raises:
        InputError: naming ``path`` and the offending ``section.key`` (the first problem found).
    """
    if not isinstance(data, dict):
        raise InputError(path, "config must be a table of sections")
    if "base_dir" in data:
        raise InputError(path, f"unknown section [base_dir] (known: {', '.join(SECTIONS)})")
    try:
        return _ADAPTER.validate_python({**data, "base_dir": base_dir})
    except pydantic.ValidationError as err:
        raise InputError(path, _problem(err.errors()[0])) from None


def _problem(e: dict[str, Any]) -> str:
    """One pydantic error as one line: ``section.key: what is wrong, got value``."""
    loc, kind = [str(x) for x in e["loc"]], e["type"]
    if kind == "value_error":  # the validators' own messages name their keys
        return str(e["ctx"]["error"])
    if kind == "unexpected_keyword_argument":
        if len(loc) == 1:
            return f"unknown section [{loc[0]}] (known: {', '.join(SECTIONS)})"
        known = ", ".join(f.name for f in dataclasses.fields(SECTIONS[loc[0]]))
        return f"unknown key {loc[0]}.{loc[1]} (known in [{loc[0]}]: {known})"
    if len(loc) == 1:
        return f"[{loc[0]}] must be a table"
    key = ".".join(loc[:2])
    if kind in ("missing", "too_long", "too_short"):  # a fixed-length list (tuple)
        return f"{key} has the wrong number of entries, got {e['input']!r}"
    if kind == "string_pattern_mismatch":
        return f"{key} must be {SECTIONS[loc[0]].__pydantic_fields__[loc[1]].description}, got {e['input']!r}"
    where = key + "".join(f"[{i}]" for i in loc[2:])
    rule = _RULES.get(kind)
    what = rule.format(**e.get("ctx", {})) if rule else e["msg"][0].lower() + e["msg"][1:]
    return f"{where} must be {what}, got {e['input']!r}" if rule else f"{where}: {what}, got {e['input']!r}"


#: pydantic error types → what the value must be, in the words of the config's documentation
_RULES = {
    "greater_than": "> {gt}",
    "greater_than_equal": "≥ {ge}",
    "less_than_equal": "≤ {le}",
    "int_type": "an integer",
    "bool_type": "true or false",
    "string_type": "a string",
    "float_type": "a number",
    "finite_number": "a finite number",
    "literal_error": "{expected}",
    "tuple_type": "a list",
    "dataclass_type": "a table",
}


def load_config(path: str | os.PathLike) -> Config:
    """Read a trainer config TOML; relative paths in it resolve against its folder.

    Raises:
        InputError: missing or unparsable file, unknown section/key, wrong type or range.
    """
    from mvbench.io import read_toml

    path = Path(path)
    data = read_toml(path, "config file")
    return config_from_dict(data, path=path, base_dir=str(path.parent.resolve()))


def dump_config(cfg: Config) -> str:
    """The config as TOML text with every key (what a checkpoint stores)."""
    import tomli_w

    return tomli_w.dumps(cfg.to_dict())


#: keys earlier versions wrote and this one no longer has (a checkpoint's stored config may hold them)
REMOVED_KEYS = {"loader": ("photometric_jitter",), "loss": ("kpt_w_body",)}


def config_from_text(text: str, base_dir: str = "") -> Config:
    """Parse TOML text written by :func:`dump_config` (e.g. from a checkpoint); keys of
    :data:`REMOVED_KEYS` are dropped, so older checkpoints stay readable."""
    from mvbench.io import parse_toml

    data = parse_toml(text)
    for sec, keys in REMOVED_KEYS.items():
        for k in keys:
            if isinstance(data.get(sec), dict):
                data[sec].pop(k, None)
    return config_from_dict(data, path=None, base_dir=base_dir)
