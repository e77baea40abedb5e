"""Shared helpers of the ``test_faults_*`` modules: a tiny synthetic cohort, copies of it to break,
the CLI run in-process with its stderr captured, and hashes of a folder's files (to show that an
existing result is untouched by a refused or failed command)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import shutil
from pathlib import Path

TINY = dict(subjects=2, train_subjects=0, sessions_per_subject=1, recordings_per_session=1,
            frames=40, cameras=3, image_size=(640, 480), seed=11)


def write_tiny_cohort(path: Path) -> Path:
    from mvbench.synth import SynthConfig, write_cohort

    # plain np.savez keypoint files, as users write them: the fault tests rewrite their arrays
    write_cohort(path, SynthConfig(**TINY, keypoint_form="plain"), overwrite=True)
    return path


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def cli(*args: str) -> tuple[int, str]:
    """``mvbench ARGS`` in-process: ``(exit code, stderr)``."""
    from mvbench.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(a) for a in args])
    return code, err.getvalue()


def error_lines(stderr: str) -> list[str]:
    """The ``mvbench: error`` lines of a command's stderr."""
    return [ln for ln in stderr.splitlines() if ln.startswith("mvbench: ")]


def hashes(folder: Path, ignore: tuple[str, ...] = ()) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` (relative path → digest), modes included; paths
    starting with one of ``ignore`` left out."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_file() and not rel.startswith(ignore):
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() + f":{p.stat().st_mode:o}"
    return out


def one_camera_file(cohort: Path, source: str = "sapiens", camera: str = "cam02") -> Path:
    """The first recording's keypoint file of ``source`` and ``camera``."""
    return sorted(cohort.glob(f"*/*/*/keypoints/{source}/{camera}.npz"))[0]


def evaluate_args(cohort: Path, out: Path, *extra: str) -> list[str]:
    return ["evaluate", str(cohort), "--model", "keypoints:sapiens", "--model", "keypoints:sam3d-sim",
            "--out", str(out), "--no-progress", *extra]
