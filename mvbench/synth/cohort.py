"""Write a synthetic infant cohort with ground truth (the cohort layout of ``docs/synthetic.md``).

```
COHORT/cohort.toml                                  # the config, heldout = [...], train = [...],
                                                    # caregiver = [...] (recordings with one; only if any)
COHORT/<subject>/<session>/session.toml             # ..., role = "heldout" | "train"
COHORT/<subject>/<session>/calibration.toml         # the true rig (usable as-is)
COHORT/<subject>/<session>/calibration_true.toml    # the same, kept as ground truth
COHORT/<subject>/<session>/<recording>/keypoints/sapiens/<cam>.npz     # goliath308
COHORT/<subject>/<session>/<recording>/keypoints/sam3d-sim/<cam>.npz   # mhr70 (held-out only)
COHORT/<subject>/<session>/<recording>/ground_truth.npz   # pose parameters, masks (load_ground_truth)
```

Every random draw comes from a stream keyed by (seed, role, subject, session, recording, purpose),
so a seed fixes the cohort, and adding subjects never changes the existing ones. A caregiver
(``SynthConfig.caregiver``, :mod:`mvbench.synth.recording`) draws from streams of its own: with it
off the cohort is the caregiver-free one bit for bit, and with it on the infant's draws are unchanged.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import shutil
from pathlib import Path
from typing import Callable

import numpy as np
import tomli_w

from mvbench import _atomic
from mvbench._toml import load_toml
from mvbench.calibfiles import write_rig
from mvbench.camera import Rig
from mvbench.cohort import GROUND_TRUTH_FILE, INDEX_FILE, Cohort, load_cohort
from mvbench.errors import InputError
from mvbench.keypoints import write_keypoints
from mvbench.synth.caregiver import sample_caregiver_log_scale
from mvbench.synth.config import SynthConfig
from mvbench.synth.models import sample_model_error
from mvbench.synth.motion import sample_log_scale, sample_motion
from mvbench.synth.recording import (
    MODEL_SOURCE,
    REFERENCE_SOURCE,
    Caregiver,
    RecordingArrays,
    simulate_recording,
)
from mvbench.synth.rig import jitter_rig, nominal_rig, single_camera_rig

COHORT_FILE = INDEX_FILE
TRUE_CALIBRATION = "calibration_true.toml"

_ROLE = {"heldout": 0, "train": 1}
_RIG, _SESSION_RIG, _SCALE, _MOTION, _SAPIENS, _MODEL_ERROR, _MODEL_NOISE = range(1, 8)
(
    _CAREGIVER_PICK,
    _CAREGIVER_SCALE,
    _CAREGIVER_MOTION,
    _CAREGIVER_SAPIENS,
    _CAREGIVER_MODEL_ERROR,
    _CAREGIVER_MODEL,
    _PEOPLE,
) = range(8, 15)
# a recording's streams by purpose (simulate_recording's draws): the stream keys before the recording's
_DRAWS = {
    "sapiens": (_SAPIENS,),
    "model": (_MODEL_NOISE,),
    "caregiver_motion": (_CAREGIVER_MOTION,),
    "caregiver_sapiens": (_CAREGIVER_SAPIENS,),
    "caregiver_model": (_CAREGIVER_MODEL, 0),
    "model_scores": (_CAREGIVER_MODEL, 1),
    f"people_{REFERENCE_SOURCE}": (_PEOPLE, 0),
    f"people_{MODEL_SOURCE}": (_PEOPLE, 1),
}


@dataclasses.dataclass(frozen=True)
class SessionPlan:
    """One session to generate."""

    role: str
    subject_index: int
    session_index: int
    subject: str
    session: str
    date: str
    recordings: tuple[str, ...]


def stream(seed: int, *keys: int) -> np.random.Generator:
    """The random stream for ``keys`` under ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, keys)]))


def subject_names(config: SynthConfig) -> tuple[list[str], list[str]]:
    """``(heldout, train)`` subject names: ``infant01`` …, ``train01`` …."""
    return (
        [f"infant{i + 1:02d}" for i in range(config.subjects)],
        [f"train{i + 1:02d}" for i in range(config.train_subjects)],
    )


def plan_sessions(config: SynthConfig) -> list[SessionPlan]:
    """Every session of the cohort, held-out infants first."""
    start = _dt.date.fromisoformat(config.start_date)
    heldout, train = subject_names(config)
    recs = tuple(f"rec{r + 1:02d}" for r in range(config.recordings_per_session))
    plans = []
    for role, names in (("heldout", heldout), ("train", train)):
        for i, name in enumerate(names):
            for s in range(config.sessions_per_subject):
                day = start + _dt.timedelta(days=3 * i + 28 * s + (1 if role == "train" else 0))
                plans.append(SessionPlan(role, i, s, name, f"s{s + 1}", day.isoformat(), recs))
    return plans


def count_recordings(config: SynthConfig) -> int:
    """How many recordings :func:`write_cohort` writes (for a progress bar)."""
    return len(plan_sessions(config)) * config.recordings_per_session


def has_caregiver(config: SynthConfig, plan: SessionPlan, recording: int) -> bool:
    """Whether a caregiver is in a recording (index ``recording`` of ``plan``): a held-out recording
    whose own draw falls below ``config.caregiver``; never a training one."""
    if plan.role != "heldout" or config.caregiver <= 0:
        return False
    keys = (_ROLE[plan.role], plan.subject_index, plan.session_index, recording)
    return bool(stream(config.seed, _CAREGIVER_PICK, *keys).random() < config.caregiver)


def caregiver_recordings(config: SynthConfig) -> list[str]:
    """``subject/session/recording`` of every recording with a caregiver, in cohort order."""
    return [
        f"{p.subject}/{p.session}/{rec}"
        for p in plan_sessions(config)
        for r, rec in enumerate(p.recordings)
        if has_caregiver(config, p, r)
    ]


def session_rig(config: SynthConfig, plan: SessionPlan) -> Rig:
    """The true rig of a session: the jittered nominal rig (held-out) or one camera (training)."""
    role = _ROLE[plan.role]
    if plan.role == "heldout":
        nominal = nominal_rig(stream(config.seed, _RIG, config.cameras), config.cameras, config.image_size)
        rng = stream(config.seed, _SESSION_RIG, role, plan.subject_index, plan.session_index)
        return jitter_rig(nominal, rng)
    rng = stream(config.seed, _SESSION_RIG, role, plan.subject_index, plan.session_index)
    return single_camera_rig(rng, "cam01", config.image_size)


def write_cohort(
    path: str | Path,
    config: SynthConfig | None = None,
    overwrite: bool = False,
    on_recording: Callable[[str], None] | None = None,
) -> Cohort:
    """Generate and write a synthetic cohort.

    Args:
        path: cohort directory (created). A non-empty directory is refused unless ``overwrite``;
            then the subjects of an earlier synthetic cohort there (per its cohort.toml) are removed
            first and other files are left alone.
        config: what to generate (default :class:`SynthConfig`).
        on_recording: called with ``subject/session/recording`` after each recording is written.

    Returns:
        The written cohort, loaded with :func:`mvbench.cohort.load_cohort`.

    Raises:
        InputError: the directory is not empty and ``overwrite`` is False.
    """
    config = config or SynthConfig()
    root = Path(path)
    _prepare_dir(root, overwrite)
    heldout, train = subject_names(config)
    for plan in plan_sessions(config):
        rig = session_rig(config, plan)
        _write_session(root, config, plan, rig, on_recording)
    doc = {"heldout": heldout, "train": train, "config": config.to_dict()}
    if config.caregiver > 0:
        doc["caregiver"] = caregiver_recordings(config)
    _atomic.write_text(root / COHORT_FILE, tomli_w.dumps(doc))
    return load_cohort(root)


def _prepare_dir(root: Path, overwrite: bool) -> None:
    if root.exists() and not root.is_dir():
        raise InputError(root, "exists and is not a directory")
    if root.is_dir() and any(root.iterdir()):
        if not overwrite:
            raise InputError(root, "directory is not empty (use --force to overwrite)")
        old = root / COHORT_FILE
        if old.is_file():
            try:
                data = load_toml(old)
            except Exception:  # noqa: BLE001 - an unreadable old index just means nothing to remove
                data = {}
            for name in list(data.get("heldout", [])) + list(data.get("train", [])):
                target = root / str(name)
                if target.is_dir() and target.parent == root:
                    shutil.rmtree(target)
            old.unlink()
    root.mkdir(parents=True, exist_ok=True)


def _write_session(
    root: Path, config: SynthConfig, plan: SessionPlan, rig: Rig, on_recording: Callable[[str], None] | None
) -> None:
    role = _ROLE[plan.role]
    sdir = root / plan.subject / plan.session
    sdir.mkdir(parents=True, exist_ok=True)
    write_rig(rig, sdir / "calibration.toml")
    write_rig(rig, sdir / TRUE_CALIBRATION)
    meta = {
        "subject": plan.subject,
        "session": plan.session,
        "date": plan.date,
        "fps": float(config.fps),
        "cameras": rig.names,
        "calibration": "calibration.toml",
        "role": plan.role,
        "recordings": list(plan.recordings),
    }
    _atomic.write_text(sdir / "session.toml", tomli_w.dumps(meta))

    # the infant: proportions fixed per subject, growing a little between sessions
    log_scale = sample_log_scale(stream(config.seed, _SCALE, role, plan.subject_index))
    log_scale = log_scale + 0.03 * plan.session_index
    model_error = sample_model_error(
        stream(config.seed, _MODEL_ERROR, role, plan.subject_index), bias_mm=config.model_bias_mm
    )
    keys = (role, plan.subject_index, plan.session_index)
    caregiver = None
    if any(has_caregiver(config, plan, r) for r in range(len(plan.recordings))):
        # the subject's caregiver, the same person in every recording; the model (trained on adults)
        # has its proportions right: no warp
        error = sample_model_error(
            stream(config.seed, _CAREGIVER_MODEL_ERROR, role, plan.subject_index),
            bias_mm=config.model_bias_mm,
        )
        size = sample_caregiver_log_scale(stream(config.seed, _CAREGIVER_SCALE, role, plan.subject_index))
        caregiver = Caregiver(size, dataclasses.replace(error, adult_warp=0.0))
    for r, rec in enumerate(plan.recordings):
        pose = sample_motion(stream(config.seed, _MOTION, *keys, r), config.frames, config.fps, log_scale)
        draws = lambda purpose, r=r: stream(config.seed, *_DRAWS[purpose], *keys, r)  # noqa: E731
        arrays = simulate_recording(
            config,
            rig,
            pose,
            draws,
            model_error if plan.role == "heldout" else None,
            caregiver if has_caregiver(config, plan, r) else None,
        )
        _write_recording(sdir / rec, config, arrays)
        if on_recording is not None:
            on_recording(f"{plan.subject}/{plan.session}/{rec}")


def _write_recording(rdir: Path, config: SynthConfig, arrays: RecordingArrays) -> None:
    packed = config.keypoint_form == "packed"
    for source, sets in arrays.sources.items():
        for cam, kp in zip(arrays.truth["cameras"].tolist(), sets):
            write_keypoints(rdir / "keypoints" / source / f"{cam}.npz", kp, compressed=False, packed=packed)
    _atomic.save_npz(rdir / GROUND_TRUTH_FILE, compressed=False, deflate=arrays.deflate, **arrays.truth)
