"""Checkpoints: one ``.npz`` per save, written atomically, holding everything a resume needs.

Layout of a run directory::

    RUN/config.toml                      # the config the run started with (every key)
    RUN/checkpoints/step_00001000.npz    # one file per save
    RUN/checkpoints/LATEST               # name of the newest complete checkpoint
    RUN/log.csv, RUN/log.jsonl           # per-term losses (see distill.train)

Keys of a checkpoint ``.npz``:

| key        | content                                                                 |
| ---------- | ----------------------------------------------------------------------- |
| ``meta``   | JSON: format_version, step, config (TOML text), layout (ParamLayout JSON), token_dim, hidden, loader state, n_head, n_opt, camera_centre |
| ``head/i`` | leaf ``i`` of the pose head (``jax.tree_util`` flatten order)            |
| ``opt/i``  | leaf ``i`` of the optimiser state                                        |

``camera_centre`` is the camera centre of a SAM 3D Body head (``"image"`` or ``"intrinsics"``,
:mod:`distill.sam3dbody_head`; null for heads without a camera): a static setting, not an array,
so it is stored here and put back on the head when it is read (:meth:`Checkpoint.head`).

Arrays are stored at their exact dtype, so a resumed run continues bit-identically. A file is
only ever complete: it is written to a temp file and renamed (``mvbench.io``); ``LATEST``
is updated after the rename and the pruning, and always names an existing file. A file damaged
afterwards (a truncated copy, a full disk) is skipped by :func:`latest_checkpoint` with a warning.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import sys
import zipfile
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np
from jaxtyping import PyTree

from mvbench import io
from mvbench.errors import InputError

FORMAT_VERSION = 1
CKPT_DIR = "checkpoints"
_STEP_NAME = re.compile(r"^step_(\d+)\.npz$")


def _flatten(tree) -> list[np.ndarray]:
    import jax

    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def _unflatten(like, arrays: list[np.ndarray], what: str, path) -> object:
    import jax
    import jax.numpy as jnp

    leaves, treedef = jax.tree_util.tree_flatten(like)
    if len(leaves) != len(arrays):
        raise InputError(path, f"checkpoint {what} has {len(arrays)} arrays; this model needs {len(leaves)}")
    out = []
    for i, (ref, a) in enumerate(zip(leaves, arrays)):
        ref_shape = np.shape(ref)
        if tuple(a.shape) != tuple(ref_shape):
            raise InputError(path, f"checkpoint {what} array {i} has shape {a.shape}, expected {ref_shape}")
        out.append(jnp.asarray(a, dtype=getattr(ref, "dtype", a.dtype)))
    return jax.tree_util.tree_unflatten(treedef, out)


@dataclasses.dataclass(frozen=True)
class CheckpointSpec:
    """What a checkpoint records to rebuild its head and run, beside the arrays.

    Attributes:
        config_text: the run's config as TOML text.
        layout_json: ``ParamLayout.to_json()`` of the head's output.
        token_dim: the head's input token size (features per token).
        hidden: the head's hidden width.
    """

    config_text: str
    layout_json: str
    token_dim: int
    hidden: int


def save_checkpoint(
    path: str | os.PathLike,
    *,
    head: PyTree,
    opt_state: PyTree,
    step: int,
    spec: CheckpointSpec,
    loader_state: dict | None = None,
    extra: dict | None = None,
) -> Path:
    """Write one checkpoint file atomically.

    Args:
        path: the ``.npz`` to write.
        head: the pose head (an Equinox module).
        opt_state: the optimiser state (or None for a head-only checkpoint, e.g. the base head).
        step: optimiser updates done.
        spec: the run's config text, the head's layout and sizes (to rebuild its structure on load).
        loader_state: JSON-able loader state.
        extra: any other JSON-able metadata.
    """
    head_leaves = _flatten(head)
    opt_leaves = [] if opt_state is None else _flatten(opt_state)
    meta = dict(
        format_version=FORMAT_VERSION,
        step=int(step),
        config=spec.config_text,
        layout=spec.layout_json,
        token_dim=int(spec.token_dim),
        hidden=int(spec.hidden),
        loader_state=loader_state,
        n_head=len(head_leaves),
        n_opt=len(opt_leaves),
        camera_centre=getattr(head, "centre", None),
        extra=extra or {},
    )
    arrays = {"meta": np.array(json.dumps(meta))}
    arrays.update({f"head/{i}": a for i, a in enumerate(head_leaves)})
    arrays.update({f"opt/{i}": a for i, a in enumerate(opt_leaves)})
    path = Path(path)
    io.save_npz(path, **arrays)
    return path


class Checkpoint:
    """A checkpoint file opened for reading (arrays are loaded eagerly; they are small).

    Attributes:
        path, step, meta (dict), config_text, layout_json, token_dim, hidden, loader_state,
        camera_centre (a SAM 3D Body head's camera centre, or None).
    """

    def __init__(self, path: str | os.PathLike):
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                self._head = [z[f"head/{i}"] for i in range(meta["n_head"])]
                self._opt = [z[f"opt/{i}"] for i in range(meta["n_opt"])]
        except FileNotFoundError:
            raise InputError(path, "checkpoint not found") from None
        except (
            OSError,
            ValueError,
            KeyError,
            json.JSONDecodeError,
            zipfile.BadZipFile,
            EOFError,
            zlib.error,
        ) as exc:
            raise InputError(path, f"unreadable checkpoint ({type(exc).__name__}: {exc})") from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise InputError(path, f"checkpoint format {meta.get('format_version')} is not {FORMAT_VERSION}")
        self.path = path
        self.meta = meta
        self.step = int(meta["step"])
        self.config_text = meta["config"]
        self.layout_json = meta["layout"]
        self.token_dim = int(meta["token_dim"])
        self.hidden = int(meta["hidden"])
        self.loader_state = meta.get("loader_state")
        self.camera_centre = meta.get("camera_centre")

    def head(self, like: PyTree) -> PyTree:
        """The stored head, poured into the structure of ``like`` (a head of the same sizes), with
        the stored camera centre (where the head has one) in place of ``like``'s."""
        if (
            self.camera_centre is not None
            and getattr(like, "centre", self.camera_centre) != self.camera_centre
        ):
            try:
                like = dataclasses.replace(like, centre=self.camera_centre)
            except ValueError as exc:
                raise InputError(self.path, f"checkpoint camera_centre: {exc}") from None
        return _unflatten(like, self._head, "head", self.path)

    def opt_state(self, like: PyTree) -> PyTree:
        """The stored optimiser state in the structure of ``like`` (``optimizer.init(head)``)."""
        if not self._opt:
            raise InputError(self.path, "checkpoint holds no optimiser state (a head-only checkpoint)")
        return _unflatten(like, self._opt, "optimiser state", self.path)


def checkpoint_name(step: int) -> str:
    return f"step_{step:08d}.npz"


def checkpoint_step(path: Path) -> int | None:
    """The step a ``step_XXXXXXXX.npz`` name stands for (``None`` for other names)."""
    m = _STEP_NAME.match(Path(path).name)
    return int(m.group(1)) if m else None


def run_checkpoints(ckdir: Path) -> list[Path]:
    """``step_*.npz`` files of a checkpoints folder, by step (oldest first)."""
    files = [p for p in Path(ckdir).glob("step_*.npz") if checkpoint_step(p) is not None]
    return sorted(files, key=checkpoint_step)


def save_run_checkpoint(run_dir: str | os.PathLike, keep: int | None = None, **kwargs: Any) -> Path:
    """Save into ``RUN/checkpoints/`` (``kwargs``: :func:`save_checkpoint`'s), prune to the newest
    ``keep``, then point ``LATEST`` at it.

    The checkpoint just written is never pruned (it is kept whatever other files the folder holds)
    and ``LATEST`` is written only once its file exists, so it always names an existing checkpoint.
    """
    ckdir = Path(run_dir) / CKPT_DIR
    path = save_checkpoint(ckdir / checkpoint_name(kwargs["step"]), **kwargs)
    if keep:
        others = [p for p in run_checkpoints(ckdir) if p.name != path.name]
        older = [p for p in others if checkpoint_step(p) < kwargs["step"]]
        newer = [p for p in others if checkpoint_step(p) > kwargs["step"]]  # another history's: not ours
        for old in newer + older[: max(0, len(older) - (keep - 1))]:
            old.unlink(missing_ok=True)
    io.write_text(ckdir / "LATEST", path.name + "\n")
    return path


def is_readable(path: Path) -> bool:
    """Whether a checkpoint file is a complete archive (every member's CRC checked)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.testzip() is None and "meta.npy" in zf.namelist()
    except (OSError, zipfile.BadZipFile, EOFError, ValueError):
        return False


def _warn_stderr(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr, flush=True)


def latest_checkpoint(
    path: str | os.PathLike, warn: Callable[[str], None] | None = _warn_stderr
) -> Path | None:
    """The checkpoint a path means: a ``.npz`` itself, or the newest *readable* one in a run or
    checkpoints folder (``LATEST``'s target first, then by step). A truncated or corrupt newer file is
    skipped with a warning (``warn``), so a run killed while a disk filled up still resumes and
    scores from its previous checkpoint."""
    path = Path(path)
    if path.is_file():
        return path
    for d in (path / CKPT_DIR, path):
        if not d.is_dir():
            continue
        cands = run_checkpoints(d)[::-1]
        latest = d / "LATEST"
        if latest.is_file():
            named = d / latest.read_text().strip()
            if named in cands:  # LATEST first, the rest newest first
                cands.remove(named)
                cands.insert(0, named)
        skipped = []
        for cand in cands:
            if is_readable(cand):
                if skipped and warn is not None:
                    warn(
                        f"{', '.join(str(p) for p in skipped)}: truncated or corrupt checkpoint skipped; "
                        f"using {cand.name} (step {checkpoint_step(cand)})"
                    )
                return cand
            skipped.append(cand)
        if skipped:
            raise InputError(d, f"no readable checkpoint: {len(skipped)} file(s), all truncated or corrupt")
    return None
