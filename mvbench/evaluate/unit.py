"""One unit of work: every model on one recording (what a Dask worker runs).

Reads the recording's files, builds or loads the cached reference, asks each model source for the
sampled frames, scores them (:mod:`mvbench.evaluate.score`) and caches each (model, recording)
result as JSON under ``CACHE/results/<model>/``. Bad input never raises here: it becomes a problem
record and missing data (n shrinks), so the rest of the cohort is still scored.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Int

from mvbench import _atomic, _digest, validation
from mvbench.errors import InputError
from mvbench.evaluate.reference import (
    ReferenceParams,
    cached_problems,
    load_or_build_reference,
    read_reference_2d,
    reference_key,
)
from mvbench.evaluate.identity import subject_of_model
from mvbench.evaluate.sampling import stack_cameras
from mvbench.evaluate.score import ModelOutput, ScoreParams, empty_sums, score_recording
from mvbench.keypoints import KeypointSet
from mvbench.sources.base import check_model_output
from mvbench.layouts import joint_set
from mvbench.sources.base import Labelled, ModelSpec, resolve
from mvbench.sources.keypoints import KeypointsSource

if TYPE_CHECKING:
    from mvbench.camera import Rig
    from mvbench.cohort import Recording
    from mvbench.evaluate.reference import Reference
    from mvbench.sources.base import ModelSource

RESULT_VERSION = 4  # 2: per-camera multi-view counts in extra; 3: identity counts, several-people outputs;
# 4: the whole-file checks of validate among its problems


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Everything a worker needs besides the recording and the models."""

    reference: ReferenceParams = ReferenceParams()
    cache_dir: Path | None = None
    min_joints: int = 4
    ref_conf_gate: float = 0.3

    @property
    def score(self) -> ScoreParams:
        r = self.reference
        return ScoreParams(
            conf_gate=r.conf_gate,
            ref_conf_gate=self.ref_conf_gate,
            min_joints=self.min_joints,
            sigma_mm=r.sigma_mm,
            refine=r.refine,
        )


@dataclasses.dataclass
class ModelResult:
    """One model on one recording: ``sums`` ``{metric: (sum, n)}`` and coverage counts."""

    sums: dict
    extra: dict
    problems: list
    from_cache: bool = False


@dataclasses.dataclass
class RecordingOutcome:
    """What :func:`evaluate_recording` returns to the driver."""

    subject: str
    session: str
    recording: str
    results: dict  # model label -> ModelResult
    problems: list  # dicts: model, subject, session, recording, camera, problem
    reference_built: bool = False
    skipped: bool = False


def _problem(rec: Recording, text: str, model: str = "", camera: str = "", unusable: bool = False) -> dict:
    """A problems.csv row; ``unusable`` marks an input that exists but could not be used (a corrupt or
    invalid file, a rejected model output, a crashed model) as opposed to data that is simply absent."""
    s = rec.session
    row = dict(
        model=model, subject=s.subject, session=s.name, recording=rec.name, camera=camera, problem=text
    )
    if unusable:
        row["unusable"] = True
    return row


def _ref_problem(rec: Recording, p: tuple[str, ...]) -> dict:
    """A reference read problem ``(camera, text[, "unusable"])`` as a problems.csv row."""
    return _problem(rec, p[1], "", p[0], unusable=len(p) > 2)


@functools.lru_cache(maxsize=64)
def _resolve_cached(spec: ModelSpec) -> ModelSource:
    return resolve(spec)


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", label)


def _result_path(cache_dir: Path, label: str, rec: Recording) -> Path:
    s = rec.session
    return Path(cache_dir) / "results" / _safe(label) / f"{s.subject}__{s.name}__{rec.name}.json"


def _result_key(
    source: ModelSource, spec_text: str, ref_key: str, config: EvalConfig, same_view: bool, rec: Recording
) -> str:
    fp = getattr(source, "fingerprint", None)
    payload = dict(
        v=RESULT_VERSION,
        label=source.name,
        spec=spec_text,
        ref=ref_key,
        same_view=same_view,
        score=dataclasses.asdict(config.score),
        fingerprint=fp(rec) if callable(fp) else "",
    )
    return _digest.key(json.dumps(payload, sort_keys=True, default=str))


def _read_result(path: Path, key: str) -> ModelResult | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if data.get("key") != key:
        return None
    sums = {m: (float(s), int(n)) for m, (s, n) in data["sums"].items()}
    return ModelResult(sums, data.get("extra", {}), data.get("problems", []), from_cache=True)


def _predict_all(
    source: ModelSource,
    rec: Recording,
    frames: Int[np.ndarray, " frames"],
    label: str,
    sizes: dict | None = None,
    reference_source: str | None = None,
    cache_dir: Path | None = None,
) -> tuple[list[KeypointSet | None], str | None, list[dict], bool]:
    """Ask ``source`` for every camera → ``(sets, layout, problems, clean)``.

    A stored source's files are first judged whole, as validate judges them
    (:mod:`mvbench.evaluate.filechecks`; the reference's own files were, when the reference was
    built, and listed there): a refused file's camera is counted as missing, each warning listed."""
    sets, problems, clean = [], [], True
    # a keypoint file's reader has validated what it returns (read_keypoints): checked once, not twice
    stored = _stored_keypoints(source)
    trusted = stored is not None
    refused: set[str] = set()
    if stored is not None:
        from mvbench.evaluate.filechecks import file_problems

        checked, refused = file_problems(rec, stored.source, sizes or {}, cache_dir)
        if stored.source != reference_source:
            for p in checked:
                text = f"{p[1]}; camera counted as missing" if len(p) > 2 else p[1]
                problems.append(_problem(rec, text, label, p[0], unusable=len(p) > 2))
    for cam in rec.session.cameras:
        if cam in refused:
            sets.append(None)
            continue
        try:
            kp = source.predict(rec, cam, frames)
            if not (trusted and (kp is None or isinstance(kp, KeypointSet))):
                kp = check_model_output(kp, label, cam)
        except InputError as exc:
            problems.append(_problem(rec, f"{exc}; camera counted as missing", label, cam, unusable=True))
            kp = None
        except Exception as exc:  # noqa: BLE001 - a model's own code failing on one camera
            problems.append(
                _problem(
                    rec,
                    f"model {label} failed on camera {cam} ({type(exc).__name__}: {exc}); "
                    "camera counted as missing",
                    label,
                    cam,
                    unusable=True,
                )
            )
            kp, clean = None, False
        else:
            if kp is None:
                problems.append(
                    _problem(
                        rec, f"model {label} has no output for camera {cam}; counted as missing", label, cam
                    )
                )
        sets.append(kp)
    layouts = [kp.layout for kp in sets if kp is not None]
    layout = layouts[0] if layouts else None
    for i, kp in enumerate(sets):
        if kp is not None and kp.layout != layout:
            problems.append(
                _problem(
                    rec,
                    f"model {label} camera {rec.session.cameras[i]}: layout {kp.layout} differs "
                    f"from {layout}; camera dropped",
                    label,
                    rec.session.cameras[i],
                    unusable=True,
                )
            )
            sets[i] = None
    for i in validation.disjoint_cameras([None if kp is None else kp.frame_index for kp in sets]):
        cam = rec.session.cameras[i]
        problems.append(
            _problem(
                rec,
                f"model {label} camera {cam}: its frames share none with the other cameras' "
                f"(check its frame_index); camera dropped",
                label,
                cam,
                unusable=True,
            )
        )
        sets[i] = None
    return sets, layout, problems, clean


def evaluate_recording(
    rec: Recording,
    models: list[ModelSpec],
    config: EvalConfig,
    same_view: bool,
    sources: dict[str, ModelSource] | None = None,
) -> RecordingOutcome:
    """Score every model on one recording (see the module docstring).

    Args:
        rec: a :class:`~mvbench.cohort.Recording`.
        models: :class:`~mvbench.sources.ModelSpec` with labels set.
        config: :class:`EvalConfig`.
        same_view: score PCK here (the subject's earliest scored recording).
        sources: already-built sources by label (in-process runs); without it each spec is
            resolved here, once per process (how Dask workers get them).
    """
    from mvbench._digest import digest_store

    with digest_store(None if config.cache_dir is None else Path(config.cache_dir) / "digests"):
        return _evaluate_recording(rec, models, config, same_view, sources)


def _evaluate_recording(
    rec: Recording,
    models: list[ModelSpec],
    config: EvalConfig,
    same_view: bool,
    sources: dict[str, ModelSource] | None,
) -> RecordingOutcome:
    s = rec.session
    out = RecordingOutcome(s.subject, s.name, rec.name, {}, [])
    sources = [((sources or {}).get(m.label) or _resolve_cached(m), str(m.spec)) for m in models]
    ref_key = reference_key(rec, config.reference)
    todo = []
    for source, spec_text in sources:
        key = _result_key(source, spec_text, ref_key, config, same_view, rec)
        path = _result_path(config.cache_dir, source.name, rec) if config.cache_dir else None
        cached = _read_result(path, key) if path is not None and path.exists() else None
        if cached is not None:
            out.results[source.name] = cached
        else:
            todo.append((source, key, path))
    if not todo:  # all resumed; the reference's own problems still belong in this run's list
        out.problems.extend(_ref_problem(rec, p) for p in cached_problems(config.cache_dir, rec, ref_key))
        for r in out.results.values():
            out.problems.extend(r.problems)
        return out
    try:
        rig = s.rig()
        ref = load_or_build_reference(rec, rig, config.reference, config.cache_dir, key=ref_key)
    except InputError as exc:
        out.problems.append(_problem(rec, f"{exc}; recording skipped", unusable=True))
        out.skipped = True
        return out
    out.reference_built = not ref.from_cache
    out.problems.extend(_ref_problem(rec, p) for p in ref.problems)
    if len(ref.frame_index) == 0 or ref.n_valid_frames == 0:
        why = (
            "no frame on the sampling stride"
            if len(ref.frame_index) == 0
            else f"the reference triangulates no keypoint in any of {len(ref.frame_index)} sampled frames"
        )
        out.problems.append(_problem(rec, f"{rec.path}: no valid frames ({why}); recording skipped"))
        out.skipped = True
        return out
    ref2d = None
    if same_view:
        refused = {p[0] for p in ref.problems if len(p) > 2 and p[0]}  # the cameras the reference left out
        ref2d = read_reference_2d(
            rec,
            config.reference,
            frames=ref.frame_index,
            subject_slot=ref.subject_slot,
            rig=rig,
            refused=refused,
        )[0]
    sizes = None
    for source, key, path in todo:
        if sizes is None and _stored_keypoints(source) is not None:
            from mvbench.evaluate.filechecks import image_sizes

            sizes = image_sizes(rec, rig)[1]
        r, clean = _score_model(rec, rig, ref, ref2d, source, config, sizes or {})
        out.results[source.name] = r
        if path is not None and clean:  # a model that crashed is retried next run, not resumed
            _atomic.write_text(
                path, json.dumps(dict(key=key, sums=r.sums, extra=r.extra, problems=r.problems))
            )
    for r in out.results.values():
        out.problems.extend(r.problems)
    return out


def _stored_keypoints(source: ModelSource) -> KeypointsSource | None:
    """The :class:`KeypointsSource` whose files ``source`` returns unchanged (itself, or under a
    label), else ``None`` (a plug-in that merely holds one may change what it reads)."""
    if type(source) is Labelled:
        source = source.inner
    return source if type(source) is KeypointsSource else None


def _score_model(
    rec: Recording,
    rig: Rig,
    ref: Reference,
    ref2d: np.ndarray | None,
    source: ModelSource,
    config: EvalConfig,
    sizes: dict,
) -> tuple[ModelResult, bool]:
    """``(result, clean)``; ``clean`` is False when the model's code raised on some camera."""
    label, frames = source.name, ref.frame_index
    sets, layout, problems, clean = _predict_all(
        source, rec, frames, label, sizes, config.reference.source, config.cache_dir
    )
    C = len(rec.session.cameras)
    extra = dict(
        cameras=C,
        cameras_with_output=sum(kp is not None for kp in sets),
        frames=int(len(frames)),
        frames_with_reference=ref.n_valid_frames,
        camera_names=list(rec.session.cameras),
    )
    if layout is None:
        problems.append(
            _problem(rec, f"model {label} has no output for this recording; nothing scored", label)
        )
        return ModelResult(empty_sums(), extra, problems), clean
    inner = _stored_keypoints(source)
    is_reference = inner is not None and inner.source == config.reference.source
    sets, counts = subject_of_model(rig, ref, sets, reference_slots=is_reference)
    extra.update(counts)
    kp2d, kp3d = stack_cameras(sets, frames, layout)
    own = None
    if is_reference and layout == ref.layout and config.reference.joints in ("nonfacial", "all"):
        own = ref.points[:, joint_set("nonfacial", layout)]  # same files, same triangulation: reuse it
    sums, more = score_recording(
        rig,
        ModelOutput(kp2d, layout, kp3d),
        ref.points,
        ref.layout,
        ref2d,
        params=config.score,
        own_points=own,
    )
    extra.update(more)
    extra["layout"] = layout
    problems.extend(
        _problem(rec, f"model {label}: {v}", label) for k, v in more.items() if k.startswith("pa_unscored_")
    )
    return ModelResult(sums, extra, problems), clean
