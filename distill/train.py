"""The training loop: base head → distilled head, with validation, logs and resumable checkpoints.

``train(cfg, run_dir)`` runs ``cfg.optim.steps`` optimiser updates (each on ``accumulation ×
batch_size`` accepted frames from :class:`distill.loader.OnlineLoader`), validates on the held-out
subjects every ``val_every`` updates (and at step 0, before any update), logs every term and
checkpoints atomically (:mod:`distill.checkpoint`). ``policy=RunPolicy(resume=True)`` continues
from the newest checkpoint in ``run_dir``; on CPU the result is bit-identical to an uninterrupted
run.

Logs (``RUN/log.csv`` and ``RUN/log.jsonl``): long rows ``step, split, term, value, weight`` plus
``weighted`` (value × weight) and ``percent`` (share of the total); ``term = total`` carries the sum
(weight 1). This is the schema :mod:`reports.losses` reads.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from distill import checkpoint as ckpt
from distill.config import Config, dump_config
from mvbench import io as mvio
from mvbench.errors import InputError
from mvbench.progress import SILENT, Progress, as_progress

if TYPE_CHECKING:
    import jax

LOG_FIELDS = ("step", "split", "term", "value", "weight", "weighted", "percent")


@dataclasses.dataclass
class TrainResult:
    """What a run ended with: the run folder, final step and head, last train/val terms."""

    run_dir: Path
    step: int
    head: object
    train_terms: dict
    val_terms: dict
    counts: dict


def log_rows(step: int, split: str, terms: dict, weights: dict) -> list[dict]:
    """Per-term rows: the weighted terms, then ``total`` (its percent is 100)."""
    total = float(terms["total"])
    rows = []
    for term, w in weights.items():
        v = float(terms[term])
        rows.append(
            dict(
                step=step,
                split=split,
                term=term,
                value=v,
                weight=float(w),
                weighted=v * w,
                percent=100.0 * v * w / total if total else float("nan"),
            )
        )
    rows.append(
        dict(step=step, split=split, term="total", value=total, weight=1.0, weighted=total, percent=100.0)
    )
    return rows


class RunLog:
    """Append-only CSV + JSONL logs; on resume, rows after the checkpoint's step are dropped."""

    def __init__(self, run_dir: Path, resume_step: int | None):
        self.csv_path, self.jsonl_path = run_dir / "log.csv", run_dir / "log.jsonl"
        if resume_step is None:
            mvio.write_text(self.csv_path, ",".join(LOG_FIELDS) + "\n")
            mvio.write_text(self.jsonl_path, "")
        else:
            self._truncate(resume_step)

    def _truncate(self, step: int) -> None:
        keep_csv = [",".join(LOG_FIELDS)]
        if self.csv_path.is_file():
            for row in csv.DictReader(io.StringIO(self.csv_path.read_text())):
                if int(row["step"]) <= step:
                    keep_csv.append(",".join(row[k] for k in LOG_FIELDS))
        keep_json = []
        if self.jsonl_path.is_file():
            keep_json = [
                ln
                for ln in self.jsonl_path.read_text().splitlines()
                if ln.strip() and json.loads(ln)["step"] <= step
            ]
        mvio.write_text(self.csv_path, "\n".join(keep_csv) + "\n")
        mvio.write_text(self.jsonl_path, "".join(ln + "\n" for ln in keep_json))

    def write(self, rows: list[dict]) -> None:
        with open(self.csv_path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=LOG_FIELDS)
            for r in rows:
                w.writerow({k: (f"{r[k]:.9g}" if isinstance(r[k], float) else r[k]) for k in LOG_FIELDS})
        with open(self.jsonl_path, "a") as fh:
            for r in rows:
                fh.write(json.dumps(r) + "\n")


_STEP_CACHE: dict = {}


def _steps(cfg: Config, loss_cfg, head):
    """``(optimizer, train_step, eval_step)``, reused across runs with the same optimiser settings,
    losses and head shapes (so a resumed run in the same process reuses the compiled step)."""
    import jax

    from distill.step import make_eval_step, make_optimizer, make_train_step

    shapes = tuple((tuple(x.shape), str(x.dtype)) for x in jax.tree_util.tree_leaves(head))
    key = (dataclasses.astuple(cfg.optim), cfg.train.train_shape_scale, loss_cfg, shapes, head.layout)
    if key not in _STEP_CACHE:
        optimizer = make_optimizer(cfg, head)
        _STEP_CACHE[key] = (optimizer, make_train_step(loss_cfg, optimizer), make_eval_step(loss_cfg))
    return _STEP_CACHE[key]


def _mean_terms(list_of_terms: list[dict]) -> dict:
    return {k: float(np.mean([float(t[k]) for t in list_of_terms])) for k in list_of_terms[0]}


def _reshape(batch: dict, A: int, B: int) -> dict:
    from distill.step import BATCH_KEYS

    return {k: batch[k].reshape((A, B) + batch[k].shape[1:]) for k in BATCH_KEYS}


RUN_FILES = ("config.toml", "log.csv", "log.jsonl", ckpt.CKPT_DIR)
RESUME_FREE_KEYS = ("optim.steps", "train.progress")  # may change on --resume without asking


def config_changes(
    old: Config, new: Config, ignore: Sequence[str] = RESUME_FREE_KEYS
) -> list[tuple[str, object, object]]:
    """``[(section.key, old value, new value)]`` where two configs differ (keys in ``ignore`` left out)."""
    a, b = old.to_dict(), new.to_dict()
    out = []
    for sec in a:
        for key in a[sec]:
            name = f"{sec}.{key}"
            if name not in ignore and a[sec][key] != b[sec].get(key):
                out.append((name, a[sec][key], b[sec].get(key)))
    return out


def check_run_dir(run_dir: Path, *, resume: bool, force: bool) -> list[Path]:
    """A fresh run may only go into an empty (or absent) folder, unless ``force``.

    Returns:
        The existing run files a forced fresh run replaces (removed only once its setup succeeded).

    Raises:
        InputError: a fresh run into a non-empty folder without ``force``; ``resume`` with ``force``.
    """
    if resume and force:
        raise InputError(None, "--resume continues a run and --force replaces it: give one of them")
    if resume or not run_dir.exists():
        return []
    if not run_dir.is_dir():
        raise InputError(run_dir, "the run folder is a file: choose another --out")
    entries = sorted(p.name for p in run_dir.iterdir())
    if entries and not force:
        n_ck = len(ckpt.run_checkpoints(run_dir / ckpt.CKPT_DIR))
        raise InputError(
            run_dir,
            f"is not empty ({', '.join(entries[:4])}{', …' if len(entries) > 4 else ''}; "
            f"{n_ck} checkpoint(s)): pass --resume to continue that run, --force to replace "
            f"it, or choose another --out",
        )
    return [run_dir / n for n in RUN_FILES if (run_dir / n).exists()]


def _remove_run_files(paths: list[Path]) -> None:
    import shutil

    for p in paths:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)


# Peak working memory of one frame in the compiled train step, measured with XLA's memory analysis
# (CPU, jax 0.7): ≈ 70 B per (triangle × patch²) of the rasterizer plus the crop's per-pixel buffers
# (5 122 triangles, patch 8: 21 MB per frame at 48×36 and 22 MB at 96×72; 9 446 triangles: 37 MB).
BYTES_PER_TRIANGLE_PX = 70
BYTES_PER_CROP_PX = 200


def step_bytes_per_frame(n_triangles: int, patch: int, crop_hw: Sequence[int]) -> int:
    """Estimated peak bytes one frame of a micro-batch needs in the train step."""
    return int(
        n_triangles * patch * patch * BYTES_PER_TRIANGLE_PX + crop_hw[0] * crop_hw[1] * BYTES_PER_CROP_PX
    )


def available_bytes(device: jax.Device) -> int | None:
    """Memory a device can still give: the accelerator's limit, or the host's MemAvailable."""
    try:
        stats = device.memory_stats() or {}
    except Exception:  # noqa: BLE001 - not every backend reports
        stats = {}
    if stats.get("bytes_limit"):
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return None


def check_batch_fits(
    batch_size: int, n_devices: int, n_triangles: int, patch: int, crop_hw: Sequence[int], device: jax.Device
) -> None:
    """Refuse, before any frame is loaded, a micro-batch whose estimated step memory exceeds what the
    device has (a batch of 100 000 would otherwise load frames for many minutes and then fail)."""
    per_frame = step_bytes_per_frame(n_triangles, patch, crop_hw)
    need = per_frame * (batch_size // max(n_devices, 1))
    have = available_bytes(device)
    if have is not None and need > have:
        fit = max(1, have // per_frame) * max(n_devices, 1)
        raise InputError(
            None,
            f"optim.batch_size = {batch_size} needs ≈ {need / 2**30:.1f} GiB per device in the "
            f"train step ({per_frame / 2**20:.0f} MiB per frame) but {have / 2**30:.1f} GiB is "
            f"available: use optim.batch_size ≤ {fit} (and optim.accumulation for a larger "
            f"effective batch)",
        )


@dataclasses.dataclass(frozen=True)
class RunPolicy:
    """What :func:`train` does about a run already in its run folder (``mvbench distill train``'s
    ``--resume``, ``--force``, ``--allow-config-change`` and ``--wait``).

    Attributes:
        resume: continue from the newest readable checkpoint in the run folder. The config must
            equal the run's except ``optim.steps`` (which may extend the run) and ``train.progress``.
        force: a fresh run replaces the run already there (its files are removed only once the new
            run's setup has succeeded).
        allow_config_change: with ``resume``, continue under the given config although it differs.
        wait: when another run holds the run folder's writer lock, wait for it (default: raise).
    """

    resume: bool = False
    force: bool = False
    allow_config_change: bool = False
    wait: bool = False


def train(
    cfg: Config,
    run_dir: str | os.PathLike,
    *,
    steps: int | None = None,
    policy: RunPolicy = RunPolicy(),
    progress: Progress = SILENT,
    devices: Sequence[jax.Device] | None = None,
) -> TrainResult:
    """Run (or resume) a distillation run.

    Args:
        cfg: the configuration; ``steps`` overrides ``cfg.optim.steps`` (total updates, including
            those done before a resume).
        run_dir: output folder (config.toml, log.csv, log.jsonl, checkpoints/). A fresh run needs it
            empty or absent.
        policy: resume, replace (``force``) or wait for a run already in ``run_dir``
            (:class:`RunPolicy`; default: a fresh run, refused if one is there or being written).
        progress: told of each update (a task ``distill`` of ``steps`` units, those done before a resume
            already completed, noted with the last train and val loss; :mod:`mvbench.progress`).
            ``False`` and ``None`` are still accepted as :data:`~mvbench.progress.SILENT`.
            ``cfg.train.progress`` is for the command line: ``mvbench distill train`` draws a bar
            when it is true.
        devices: devices for data parallelism (default: all local devices).

    Raises:
        InputError: a run folder that cannot be written or that another run is writing
            (:mod:`mvbench._lock`); bad cohort or sources; a fresh run into a non-empty folder without ``force``; no
            checkpoint to resume; a changed config on resume without ``allow_config_change``; batch
            not divisible by devices or too large for memory.
    """
    from mvbench._lock import writer_lock
    from mvbench._outputs import check_output

    progress = as_progress(progress)
    run_dir = check_output(run_dir, "--out", "dir")
    # the lock file beside the run folder: a fresh run refused before it starts leaves no folder behind
    with writer_lock(
        run_dir.parent,
        "mvbench distill train",
        name=f".{run_dir.name}.mvbench.lock",
        what=str(run_dir),
        clean=run_dir,
        wait=policy.wait,
    ):
        return _train(cfg, run_dir, steps, policy, progress, devices)


def _train(
    cfg: Config,
    run_dir: Path,
    steps: int | None,
    policy: RunPolicy,
    progress: Progress,
    devices: Sequence[jax.Device] | None,
) -> TrainResult:
    """:func:`train` under the run folder's writer lock."""
    import jax

    from distill import components
    from distill.config import config_from_text
    from distill.loader import OnlineLoader
    from distill.losses import loss_weights
    from distill.step import Placement
    from mvbench.cohort import load_cohort

    replaced = check_run_dir(run_dir, resume=policy.resume, force=policy.force)
    start, changed = None, []
    if policy.resume:
        path = ckpt.latest_checkpoint(run_dir)
        if path is None:
            raise InputError(
                run_dir,
                "nothing to resume: no checkpoint in this run directory (a run stopped "
                "before its first checkpoint: start it again with --force)",
            )
        start = ckpt.Checkpoint(path)
        stored = config_from_text(start.config_text, base_dir=cfg.base_dir)
        given = cfg.absolute() if cfg.data.cohort else cfg
        changed = config_changes(stored, given)
        if changed and not policy.allow_config_change:
            listed = "; ".join(f"{k}: {a!r} → {b!r}" for k, a, b in changed[:6])
            more = f"; and {len(changed) - 6} more" if len(changed) > 6 else ""
            raise InputError(
                run_dir,
                f"--resume with a changed config ({listed}{more}): restore the run's values, "
                f"or pass --allow-config-change to continue under the new ones",
            )
        cfg = (
            given
            if changed
            else stored.replace(optim={"steps": given.optim.steps}, train={"progress": given.train.progress})
        )
    if not cfg.data.cohort:
        raise InputError(None, "[data] cohort is not set")
    cfg = cfg.absolute()
    total_steps = int(steps if steps is not None else cfg.optim.steps)
    place = Placement(devices)
    o = cfg.optim
    if o.batch_size % place.n:
        raise InputError(None, f"optim.batch_size = {o.batch_size} is not divisible by the {place.n} devices")

    rig = components.student_body(cfg)
    check_batch_fits(
        o.batch_size,
        place.n,
        int(rig.faces.shape[0]),
        cfg.loss.render_patch,
        cfg.data.crop_hw,
        place.devices[0],
    )
    features = components.make_features(cfg, rig)
    teacher = components.make_teacher(cfg)
    loader = OnlineLoader(cfg, load_cohort(cfg.resolve(cfg.data.cohort)), teacher, features)
    base = components.base_head_for(cfg)
    if features.token_dim != base.token_dim:
        raise InputError(
            None, f"feature source gives {features.token_dim}-d tokens; the head takes {base.token_dim}"
        )
    loss_cfg = cfg.loss
    optimizer, train_step, eval_step = _steps(cfg, loss_cfg, base)
    weights = loss_weights(loss_cfg)
    head, opt_state, step = base, optimizer.init(base), 0
    if start is not None:
        head, opt_state, step = start.head(base), start.opt_state(opt_state), start.step
        loader.load_state_dict(start.loader_state)
    # the setup succeeded: only now is anything of an existing run replaced
    run_dir.mkdir(parents=True, exist_ok=True)
    _remove_run_files(replaced)
    if start is None or changed:
        mvio.write_text(run_dir / "config.toml", dump_config(cfg))
    log = RunLog(run_dir, None if start is None else step)
    rig_d, head, opt_state = place.replicate(rig), place.replicate(head), place.replicate(opt_state)
    val = loader.validation_batches(cfg.train.val_batches, o.batch_size)

    def validate(h) -> dict:
        if not val:
            return {}
        return _mean_terms(
            [jax.device_get(eval_step(h, rig_d, place.batch(b, accumulated=False))) for b in val]
        )

    def save(h, s, t) -> None:
        spec = ckpt.CheckpointSpec(
            config_text=dump_config(cfg),
            layout_json=rig.layout.to_json(),
            token_dim=features.token_dim,
            hidden=int(h.hidden),
        )
        ckpt.save_run_checkpoint(
            run_dir,
            keep=cfg.train.keep_checkpoints,
            head=jax.device_get(h),
            opt_state=jax.device_get(t),
            step=s,
            spec=spec,
            loader_state=loader.state_dict(),
            extra=dict(counts=loader.counts, val_subjects=loader.val_subjects),
        )

    val_terms, train_terms = {}, {}
    if start is None:
        val_terms = validate(head)
        if val_terms:
            log.write(log_rows(0, "val", val_terms, weights))
    pending: list[dict] = []
    with progress.task("distill", total=total_steps, completed=step) as bar:
        while step < total_steps:
            batch = loader.next_batch(o.accumulation * o.batch_size)
            head, opt_state, terms = train_step(
                head, opt_state, rig_d, place.batch(_reshape(batch, o.accumulation, o.batch_size))
            )
            step += 1
            pending.append(terms)
            last = step == total_steps
            if step % cfg.train.log_every == 0 or last:
                train_terms = _mean_terms(jax.device_get(pending))
                pending = []
                log.write(log_rows(step, "train", train_terms, weights))
            if step % cfg.train.val_every == 0 or last:
                val_terms = validate(head) or val_terms
                if val_terms:
                    log.write(log_rows(step, "val", val_terms, weights))
            if step % cfg.train.ckpt_every == 0 or last:
                save(head, step, opt_state)
            bar.advance(note=_loss_note(train_terms.get("total"), val_terms.get("total")))
    return TrainResult(run_dir, step, jax.device_get(head), train_terms, val_terms, dict(loader.counts))


def _loss_note(train_total: float | None, val_total: float | None) -> str:
    """``loss 0.1234 val 0.5678``, of the losses known so far."""
    return " ".join(f"{k} {v:.4g}" for k, v in (("loss", train_total), ("val", val_total)) if v is not None)
