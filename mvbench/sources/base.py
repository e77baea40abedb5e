"""The model-source interface and the resolution of ``--model`` specs.

A *model source* is anything that gives, for one recording and camera, 2D keypoints with
confidences in its own layout and optionally camera-frame 3D keypoints, for the sampled frames
the harness asks for. Specs (``docs/cli.md``):

| spec                              | resolves to                                                       |
| --------------------------------- | ----------------------------------------------------------------- |
| ``keypoints:SOURCE``              | the files ``<recording>/keypoints/SOURCE/<camera>.npz``           |
| ``module:pkg.mod:factory[:k=v,…]``| ``factory(**options)`` (``pkg.mod`` may also be a ``.py`` path)    |
| ``onnx:PATH[:k=v…]``, ``torch:PATH[:k=v…]`` | a top-down 2D model run on the videos (:mod:`mvbench.models`) |
| ``trc:PATTERN[:up=y,…]``          | another tool's 3D file per recording (:mod:`mvbench.sources.trc`)  |
| an existing filesystem path       | entry point ``checkpoint`` of group ``mvbench.models``, ``f(path)`` |
| any other bare name               | entry point of that name, ``factory()``                           |

``NAME=SPEC`` sets the column label. Unknown specs raise :class:`~mvbench.errors.InputError`
listing what is known.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from jaxtyping import Int

from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet

if TYPE_CHECKING:
    from mvbench.cohort import Recording

ENTRY_POINT_GROUP = "mvbench.models"

#: the ``--model`` help of every command that scores or draws a model (evaluate, overlay)
MODEL_SPEC_HELP = ("[NAME=]SPEC; SPEC is keypoints:SOURCE (the cohort's files), trc:PATTERN (another tool's 3D; "
                   "PATTERN relative to each recording folder), onnx:PATH[:k=v...] or torch:PATH[:k=v...] (a 2D "
                   "model run on the videos), module:pkg.mod:factory, a checkpoint path, or an entry-point name "
                   "(docs/cli.md)")
_LABEL_RE = re.compile(r"^[A-Za-z0-9_.\-+]+$")


@runtime_checkable
class ModelSource(Protocol):
    """A pose model the harness can score.

    Attributes:
        name: the label of this model in result tables.

    ``predict(recording, camera, frame_index)`` returns a :class:`~mvbench.KeypointSet` with 2D
    ``keypoints`` ``[T', J, 3]`` (x px, y px, confidence) in the source's own ``layout`` and
    optional ``keypoints_3d`` ``[T', J, 3]`` (camera frame, mm), for frames of ``frame_index``
    (``[T]`` int64, the sampled frames) — frames it lacks are simply absent, NaN entries are
    missing detections; or ``None`` when this camera has no output (counted as missing). It may
    raise :class:`~mvbench.errors.InputError` for a bad file (reported, camera counted missing).

    Optionally ``fingerprint(recording) -> str``: changes whenever the source's output for that
    recording could change (file sizes and mtimes, a checkpoint hash); cached results are reused
    only while it is unchanged. A source without it is cached by its spec alone: after changing
    the model's code, delete ``DIR/cache/results/<label>/`` or use a new label.
    """

    name: str

    def predict(self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]) -> KeypointSet | None: ...


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """A parsed ``--model`` argument: the table label and the spec it resolves from."""

    label: str | None
    spec: str

    def __str__(self) -> str:
        return f"{self.label}={self.spec}" if self.label else self.spec


def parse_model_arg(arg: str) -> ModelSpec:
    """Split ``NAME=SPEC`` (NAME: letters, digits, ``_.-+``) from a bare ``SPEC``.

    ``module:pkg.mod:factory:k=v`` is a bare spec (its part before ``=`` contains ``:``).
    """
    head, sep, tail = arg.partition("=")
    if sep and tail and _LABEL_RE.match(head) and not Path(arg).exists():
        return ModelSpec(head, tail)
    return ModelSpec(None, arg)


def registered_models() -> dict:
    """Entry points of group ``mvbench.models``, by name."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def known_specs() -> list[str]:
    """Human-readable list of what a spec may be (for error messages)."""
    names = sorted(registered_models())
    return ["keypoints:SOURCE", "module:pkg.mod:factory", "trc:PATTERN", "onnx:PATH[:k=v...]", "torch:PATH[:k=v...]",
            "PATH (checkpoint)"] + names


def resolve(spec: str | ModelSpec) -> ModelSource:
    """Build the :class:`ModelSource` a spec names, with its label applied.

    Raises:
        InputError: the spec names nothing known, or its factory fails to import.
    """
    ms = parse_model_arg(spec) if isinstance(spec, str) else spec
    s = ms.spec
    if s.startswith("keypoints:"):
        from mvbench.sources.keypoints import KeypointsSource

        source = KeypointsSource(s.split(":", 1)[1])
    elif s.startswith("trc:"):
        from mvbench.sources.trc import TrcSource

        source = TrcSource(s)
    elif s.startswith("module:"):
        from mvbench.sources.module import load_module_source

        source = load_module_source(s)
    elif s.startswith(("onnx:", "torch:")):
        from mvbench.models.source import load_pose_source

        source = load_pose_source(s)
    else:
        from mvbench.sources.entrypoints import load_entry_point_source

        source = load_entry_point_source(s)
    if not callable(getattr(source, "predict", None)):
        raise InputError(None, f"model spec {s!r} did not give a model source (object without predict())")
    if ms.label:
        source = Labelled(source, ms.label)
    elif not getattr(source, "name", None):
        source = Labelled(source, s)
    return source


class Labelled:
    """A source under another table label (delegates everything else)."""

    def __init__(self, inner, name: str):
        self.inner = inner
        self.name = name

    def predict(self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]) -> KeypointSet | None:
        return self.inner.predict(recording, camera, frame_index)

    def fingerprint(self, recording: Recording) -> str:
        fp = getattr(self.inner, "fingerprint", None)
        return fp(recording) if callable(fp) else ""

    def __getattr__(self, item):  # e.g. a source's own extra attributes
        if item == "inner":
            raise AttributeError(item)
        return getattr(self.inner, item)
