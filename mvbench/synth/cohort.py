"""Write a synthetic infant cohort with ground truth (DESIGN §4 layout).

```
COHORT/cohort.toml                                  # the config, heldout = [...], train = [...]
COHORT/<subject>/<session>/session.toml             # ..., role = "heldout" | "train"
COHORT/<subject>/<session>/calibration.toml         # the true rig (usable as-is)
COHORT/<subject>/<session>/calibration_true.toml    # the same, kept as ground truth
COHORT/<subject>/<session>/<recording>/keypoints/sapiens/<cam>.npz     # goliath308
COHORT/<subject>/<session>/<recording>/keypoints/sam3d-sim/<cam>.npz   # mhr70 (held-out only)
COHORT/<subject>/<session>/<recording>/ground_truth.npz   # pose parameters, masks (load_ground_truth)
```

Every random draw comes from a stream keyed by (seed, role, subject, session, recording, purpose),
so a seed fixes the cohort, and adding subjects never changes the existing ones.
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
from mvbench.calibfiles._toml import load_toml
from mvbench.camera import Rig
from mvbench.cohort import GROUND_TRUTH_FILE, Cohort, load_cohort
from mvbench.errors import InputError
from mvbench.keypoints import KeypointSet, write_keypoints
from mvbench.skeleton import keypoints_world
from mvbench.synth.config import SynthConfig
from mvbench.synth.detections import bbox_from_keypoints, project_rig, sapiens_detections, visibility
from mvbench.synth.models import sample_model_error, simulate_monocular
from mvbench.synth.motion import sample_log_scale, sample_motion
from mvbench.synth.rig import jitter_rig, nominal_rig, single_camera_rig

COHORT_FILE = "cohort.toml"
TRUE_CALIBRATION = "calibration_true.toml"
REFERENCE_SOURCE = "sapiens"
MODEL_SOURCE = "sam3d-sim"

_ROLE = {"heldout": 0, "train": 1}
_RIG, _SESSION_RIG, _SCALE, _MOTION, _SAPIENS, _MODEL_ERROR, _MODEL_NOISE = range(1, 8)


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
    return ([f"infant{i + 1:02d}" for i in range(config.subjects)],
            [f"train{i + 1:02d}" for i in range(config.train_subjects)])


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


def session_rig(config: SynthConfig, plan: SessionPlan) -> Rig:
    """The true rig of a session: the jittered nominal rig (held-out) or one camera (training)."""
    role = _ROLE[plan.role]
    if plan.role == "heldout":
        nominal = nominal_rig(stream(config.seed, _RIG, config.cameras), config.cameras, config.image_size)
        rng = stream(config.seed, _SESSION_RIG, role, plan.subject_index, plan.session_index)
        return jitter_rig(nominal, rng)
    rng = stream(config.seed, _SESSION_RIG, role, plan.subject_index, plan.session_index)
    return single_camera_rig(rng, "cam01", config.image_size)


def write_cohort(path: str | Path, config: SynthConfig | None = None, overwrite: bool = False,
                 on_recording: Callable[[str], None] | None = None) -> Cohort:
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


def _write_session(root: Path, config: SynthConfig, plan: SessionPlan, rig: Rig,
                   on_recording: Callable[[str], None] | None) -> None:
    role = _ROLE[plan.role]
    sdir = root / plan.subject / plan.session
    sdir.mkdir(parents=True, exist_ok=True)
    rig.save(sdir / "calibration.toml")
    rig.save(sdir / TRUE_CALIBRATION)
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
    model_error = sample_model_error(stream(config.seed, _MODEL_ERROR, role, plan.subject_index),
                                     bias_mm=config.model_bias_mm)
    keys = (role, plan.subject_index, plan.session_index)
    for r, rec in enumerate(plan.recordings):
        pose = sample_motion(stream(config.seed, _MOTION, *keys, r), config.frames, config.fps, log_scale)
        rdir = sdir / rec
        _write_recording(rdir, config, rig, pose, stream(config.seed, _SAPIENS, *keys, r),
                         model_error if plan.role == "heldout" else None,
                         stream(config.seed, _MODEL_NOISE, *keys, r))
        if on_recording is not None:
            on_recording(f"{plan.subject}/{plan.session}/{rec}")


def _write_recording(rdir: Path, config: SynthConfig, rig: Rig, pose, rng_sapiens, model_error, rng_model) -> None:
    T = config.frames
    packed = config.keypoint_form == "packed"
    frame_index = np.arange(T, dtype=np.int64)
    pos, rot = pose.joints()
    kw = keypoints_world(pos, rot, pose.log_scale, pose.expression)  # [T, 308, 3]
    clean_px, in_front = project_rig(rig, kw)
    visible = visibility(rig, pos, rot, kw, pose.log_scale)
    sapiens, outlier = sapiens_detections(rng_sapiens, clean_px, visible, in_front, config.image_size,
                                          config.noise_px, config.outlier_rate, config.drop_rate)
    for c, cam in enumerate(rig.names):
        kp = KeypointSet(sapiens[c], frame_index, "goliath308", bbox=bbox_from_keypoints(sapiens[c]))
        write_keypoints(rdir / "keypoints" / REFERENCE_SOURCE / f"{cam}.npz", kp, compressed=False, packed=packed)
    if model_error is not None:
        model_kp, model_3d = simulate_monocular(rng_model, pose, rig, model_error)
        for c, cam in enumerate(rig.names):
            kp = KeypointSet(model_kp[c], frame_index, "mhr70", keypoints_3d=model_3d[c],
                             bbox=bbox_from_keypoints(model_kp[c]))
            write_keypoints(rdir / "keypoints" / MODEL_SOURCE / f"{cam}.npz", kp, compressed=False, packed=packed)
    _atomic.save_npz(
        rdir / GROUND_TRUTH_FILE,
        compressed=False,
        # masks: ~2 MB per 400 frames × 8 cameras, ~0.1 MB deflated; joint_rotvec: half its angles are 0
        # (joints that do not move), 0.47 → 0.25 MB per 400 frames; the other members barely shrink
        deflate=("visibility", "sapiens_outlier", "joint_rotvec"),
        frame_index=frame_index,  # keypoints_3d (kw) is not stored: load_ground_truth recomputes it
        root_R=pose.root_R,
        root_t=pose.root_t,
        joint_rotvec=pose.joint_rotvec,
        log_scale=pose.log_scale,
        expression=pose.expression,
        cameras=np.array(rig.names),
        visibility=visible,
        sapiens_outlier=outlier,
    )
