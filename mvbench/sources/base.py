"""The model-source interface and the resolution of ``--model`` specs.

A *model source* is anything that gives, for one recording and camera, 2D keypoints with
confidences in its own layout and optionally camera-frame 3D keypoints, for the sampled frames
the harness asks for. Every spec has one form, ``KIND:TARGET[:key=value...][:flag...]``
(:mod:`mvbench.sources.spec`); the kind picks the factory (:mod:`mvbench.sources.registry`):

| spec                              | resolves to                                                       |
| --------------------------------- | ----------------------------------------------------------------- |
| ``keypoints:SOURCE``              | the files ``<recording>/keypoints/SOURCE/<camera>.npz``           |
| ``module:pkg.mod:factory[:k=v…]`` | ``factory(**options)`` (``pkg.mod`` may also be a ``.py`` path)    |
| ``onnx:PATH[:k=v…]``, ``torch:PATH[:k=v…]`` | a top-down 2D model run on the videos (:mod:`mvbench.models`) |
| ``trc:PATTERN[:up=y…]``           | another tool's 3D file per recording (:mod:`mvbench.sources.trc`)  |
| an existing filesystem path       | entry point ``checkpoint`` of group ``mvbench.models``, ``f(path)`` |
| ``NAME[:TARGET][:k=v…]``          | entry point ``NAME``, ``f(TARGET, **options)`` (``f(**options)``)  |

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

from mvbench import validation
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet
from mvbench.sources import registry
from mvbench.sources.registry import ENTRY_POINT_GROUP as ENTRY_POINT_GROUP
from mvbench.sources.registry import known_specs as known_specs
from mvbench.sources.registry import registered_models as registered_models

if TYPE_CHECKING:
    from mvbench.cohort import Recording

#: the ``--model`` help of every command that scores or draws a model (evaluate, overlay)
MODEL_SPEC_HELP = (
    "[NAME=]SPEC; SPEC is keypoints:SOURCE (the cohort's files), trc:PATTERN (another tool's 3D; "
    "PATTERN relative to each recording folder), onnx:PATH[:k=v...] or torch:PATH[:k=v...] (a 2D "
    "model run on the videos), module:pkg.mod:factory[:k=v...], a checkpoint path, or an "
    "entry-point name[:k=v...] (docs/cli.md)"
)
_LABEL_RE = re.compile(r"^[A-Za-z0-9_.\-+]+$")


@runtime_checkable
class ModelSource(Protocol):
    """A pose model the harness can score (what :func:`resolve` returns for every spec).

    Attributes:
        name: the label of this model in result tables (unique within one evaluation).

    A plug-in may leave out :meth:`fingerprint`: :func:`resolve` then supplies one that returns
    ``""``, so its results are cached by its spec alone (after changing the model's code, delete
    ``DIR/cache/results/<label>/`` or use a new label).
    """

    name: str

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]
    ) -> KeypointSet | None:
        """The model's output for one camera of one recording at the sampled frames.

        Args:
            recording: the recording (its folder, session, rig and files).
            camera: the camera's name in the session's calibration.
            frame_index: ``[T]`` int64, the frames the harness samples, ascending.

        Returns:
            A :class:`~mvbench.KeypointSet` in the source's own ``layout`` (``J`` keypoints) for
            ``T' <= T`` of those frames: ``frame_index`` ``[T']`` (a subset of the request; frames
            the source lacks are simply absent), ``keypoints`` ``[T', J, 3]`` (x px, y px in the
            camera's image, OpenCV pixel centres; confidence in [0, 1]) and optionally
            ``keypoints_3d`` ``[T', J, 3]`` (camera frame, mm). NaN coordinates or confidence 0
            mark missing detections. ``None`` when this camera has no output at all (counted as
            missing, not as an error).

        Raises:
            InputError: a bad input file (reported; the camera is counted missing).
        """
        ...

    def fingerprint(self, recording: Recording) -> str:
        """A string that changes whenever :meth:`predict`'s output for ``recording`` could change
        (content digests of the files it reads for that recording, the weights' digest, its
        settings) and is otherwise the same in every process: cached results are reused only
        while it is unchanged."""
        ...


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


def resolve(spec: str | ModelSpec) -> ModelSource:
    """Build the :class:`ModelSource` a spec names, with its label applied.

    Raises:
        InputError: the spec names nothing known, is malformed, or its factory fails to import.
    """
    ms = parse_model_arg(spec) if isinstance(spec, str) else spec
    s = ms.spec
    source = registry.build(s)
    if not callable(getattr(source, "predict", None)):
        raise InputError(None, f"model spec {s!r} did not give a model source (object without predict())")
    if ms.label:
        source = Labelled(source, ms.label)
    elif not getattr(source, "name", None):
        source = Labelled(source, s)
    elif not callable(getattr(source, "fingerprint", None)):
        source = Labelled(source, source.name)
    return source


class Labelled:
    """A source under another table label (delegates everything else)."""

    def __init__(self, inner, name: str):
        self.inner = inner
        self.name = name

    def predict(
        self, recording: Recording, camera: str, frame_index: Int[np.ndarray, " frames"]
    ) -> KeypointSet | None:
        return self.inner.predict(recording, camera, frame_index)

    def fingerprint(self, recording: Recording) -> str:
        fp = getattr(self.inner, "fingerprint", None)
        return fp(recording) if callable(fp) else ""

    def __getattr__(self, item):  # e.g. a source's own extra attributes
        if item == "inner":
            raise AttributeError(item)
        return getattr(self.inner, item)


def check_model_output(out: object, label: str, camera: str) -> KeypointSet | None:
    """What a model source's ``predict`` returned for one camera: ``None`` (no output) or a valid
    :class:`~mvbench.keypoints.KeypointSet`.

    Raises:
        InputError: naming the model and the camera (the harness reports it and counts the camera
            as unusable, so one bad plug-in never aborts the run).
    """
    where = f"model {label} camera {camera}"
    if out is None:
        return None
    if not isinstance(out, KeypointSet):
        raise InputError(
            where,
            f"predict() returned {type(out).__module__}.{type(out).__name__}, not a "
            f"mvbench.KeypointSet(keypoints, frame_index, layout)",
        )
    validation.check_keypoint_set(out, where)
    return out
