"""The training loop: base head → distilled head, with validation, logs and resumable checkpoints.

``train(cfg, run_dir)`` runs ``cfg.optim.steps`` optimiser updates (each on ``accumulation ×
batch_size`` accepted frames from :class:`distill.loader.OnlineLoader`), validates on the held-out
subjects every ``val_every`` updates (and at step 0, before any update), logs every term and
checkpoints atomically (:mod:`distill.checkpoint`). ``resume=True`` continues from the newest
checkpoint in ``run_dir``; on CPU the result is bit-identical to an uninterrupted run.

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

import numpy as np

from distill import checkpoint as ckpt
from distill.config import Config, core_loss_config, dump_config
from mvbench import _atomic
from mvbench.errors import InputError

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
        rows.append(dict(step=step, split=split, term=term, value=v, weight=float(w), weighted=v * w,
                         percent=100.0 * v * w / total if total else float("nan")))
    rows.append(dict(step=step, split=split, term="total", value=total, weight=1.0, weighted=total, percent=100.0))
    return rows


class RunLog:
    """Append-only CSV + JSONL logs; on resume, rows after the checkpoint's step are dropped."""

    def __init__(self, run_dir: Path, resume_step: int | None):
        self.csv_path, self.jsonl_path = run_dir / "log.csv", run_dir / "log.jsonl"
        if resume_step is None:
            _atomic.write_text(self.csv_path, ",".join(LOG_FIELDS) + "\n")
            _atomic.write_text(self.jsonl_path, "")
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
            keep_json = [ln for ln in self.jsonl_path.read_text().splitlines() if ln.strip() and json.loads(ln)["step"] <= step]
        _atomic.write_text(self.csv_path, "\n".join(keep_csv) + "\n")
        _atomic.write_text(self.jsonl_path, "".join(ln + "\n" for ln in keep_json))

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


def train(cfg: Config, run_dir: str | os.PathLike, *, steps: int | None = None, resume: bool = False,
          progress: bool | None = None, devices=None) -> TrainResult:
    """Run (or resume) a distillation run.

    Args:
        cfg: the configuration; ``steps`` overrides ``cfg.optim.steps`` (total updates, including
            those done before a resume).
        run_dir: output folder (config.toml, log.csv, log.jsonl, checkpoints/).
        resume: continue from the newest checkpoint in ``run_dir`` (its config is used; ``steps``
            may extend the run).
        progress: show a Rich progress bar (default ``cfg.train.progress``).
        devices: devices for data parallelism (default: all local devices).

    Raises:
        InputError: bad cohort or sources, no checkpoint to resume, batch not divisible by devices.
    """
    import jax

    from distill import components
    from distill.loader import OnlineLoader
    from distill.losses import loss_weights
    from distill.step import Placement
    from mvbench.cohort import load_cohort

    run_dir = Path(run_dir)
    start = None
    if resume:
        path = ckpt.latest_checkpoint(run_dir)
        if path is None:
            raise InputError(run_dir, "nothing to resume: no checkpoint in this run directory")
        start = ckpt.Checkpoint(path)
        from distill.config import config_from_text

        cfg = config_from_text(start.config_text, base_dir=cfg.base_dir)
    if not cfg.data.cohort:
        raise InputError(None, "[data] cohort is not set")
    cfg = cfg.absolute()
    total_steps = int(steps if steps is not None else cfg.optim.steps)
    place = Placement(devices)
    o = cfg.optim
    if o.batch_size % place.n:
        raise InputError(None, f"optim.batch_size = {o.batch_size} is not divisible by the {place.n} devices")
    run_dir.mkdir(parents=True, exist_ok=True)
    if start is None:
        _atomic.write_text(run_dir / "config.toml", dump_config(cfg))

    rig = components.student_body(cfg)
    features = components.make_features(cfg, rig)
    teacher = components.make_teacher(cfg)
    loader = OnlineLoader(cfg, load_cohort(cfg.resolve(cfg.data.cohort)), teacher, features)
    base = components.base_head_for(cfg)
    if features.token_dim != base.token_dim:
        raise InputError(None, f"feature source gives {features.token_dim}-d tokens; the head takes {base.token_dim}")
    loss_cfg = core_loss_config(cfg)
    optimizer, train_step, eval_step = _steps(cfg, loss_cfg, base)
    weights = loss_weights(loss_cfg)
    head, opt_state, step = base, optimizer.init(base), 0
    if start is not None:
        head, opt_state, step = start.head(base), start.opt_state(opt_state), start.step
        loader.load_state_dict(start.loader_state)
    log = RunLog(run_dir, None if start is None else step)
    rig_d, head, opt_state = place.replicate(rig), place.replicate(head), place.replicate(opt_state)
    val = loader.validation_batches(cfg.train.val_batches, o.batch_size)

    def validate(h) -> dict:
        if not val:
            return {}
        return _mean_terms([jax.device_get(eval_step(h, rig_d, place.batch(b, accumulated=False))) for b in val])

    def save(h, s, t) -> None:
        ckpt.save_run_checkpoint(run_dir, keep=cfg.train.keep_checkpoints, head=jax.device_get(h),
                                 opt_state=jax.device_get(t), step=s, config_text=dump_config(cfg),
                                 layout_json=rig.layout.to_json(), token_dim=features.token_dim,
                                 hidden=int(h.hidden), loader_state=loader.state_dict(),
                                 extra=dict(counts=loader.counts, val_subjects=loader.val_subjects))

    val_terms, train_terms = {}, {}
    if start is None:
        val_terms = validate(head)
        if val_terms:
            log.write(log_rows(0, "val", val_terms, weights))
    show = cfg.train.progress if progress is None else progress
    bar = _progress(show, total_steps, step)
    pending: list[dict] = []
    with bar:
        while step < total_steps:
            batch = loader.next_batch(o.accumulation * o.batch_size)
            head, opt_state, terms = train_step(head, opt_state, rig_d, place.batch(_reshape(batch, o.accumulation, o.batch_size)))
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
            bar.advance(train_terms.get("total"), val_terms.get("total"))
    return TrainResult(run_dir, step, jax.device_get(head), train_terms, val_terms, dict(loader.counts))


class _NoBar:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def advance(self, *a):
        pass


class _Bar(_NoBar):
    def __init__(self, total: int, done: int):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._p = Progress(TextColumn("distill"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                           TextColumn("{task.fields[info]}"))
        self._task = self._p.add_task("train", total=total, completed=done, info="")

    def __enter__(self):
        self._p.__enter__()
        return self

    def __exit__(self, *exc):
        return self._p.__exit__(*exc)

    def advance(self, train_total=None, val_total=None):
        info = " ".join(f"{k} {v:.4g}" for k, v in (("loss", train_total), ("val", val_total)) if v is not None)
        self._p.update(self._task, advance=1, info=info)


def _progress(show: bool, total: int, done: int):
    return _Bar(total, done) if show else _NoBar()
