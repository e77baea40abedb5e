"""Shared helpers of the ``test_faults_*`` modules: a tiny synthetic cohort, copies of it to break,
the CLI run in-process with its stderr captured, and hashes of a folder's files (to show that an
existing result is untouched by a refused or failed command)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import shutil
import subprocess
from pathlib import Path

TINY = dict(
    subjects=2,
    train_subjects=0,
    sessions_per_subject=1,
    recordings_per_session=1,
    frames=40,
    cameras=3,
    image_size=(640, 480),
    seed=11,
)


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
    code, _, err = cli_output(*args)
    return code, err


def cli_output(*args: str) -> tuple[int, str, str]:
    """``mvbench ARGS`` in-process: ``(exit code, stdout, stderr)``."""
    from mvbench.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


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
    return [
        "evaluate",
        str(cohort),
        "--model",
        "keypoints:sapiens",
        "--model",
        "keypoints:sam3d-sim",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


# ---- real processes, real read-only folders ------------------------------------------------------

RUN_CLI = "import sys; from mvbench.cli import run; sys.argv[0] = 'mvbench'; run()"


def child_env(**extra: str) -> dict:
    import os

    return dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1", **extra)


def cli_process(*args, **popen):
    """``mvbench ARGS`` as its own process (``subprocess.Popen``, text pipes)."""
    import sys

    popen.setdefault("env", child_env())
    return subprocess.Popen(
        [sys.executable, "-c", RUN_CLI, *[str(a) for a in args]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )


def can_mount_readonly() -> bool:
    """Whether this machine lets a child process bind-mount a folder read-only in its own mount
    namespace (``unshare -m``: root, or a user namespace) — the tests run as root, for whom file
    modes are no obstacle, so a read-only mount is what makes a folder really unwritable."""
    import shutil

    if shutil.which("unshare") is None:
        return False
    probe = (
        "d=$(mktemp -d) && mount --bind $d $d && mount -o remount,bind,ro $d $d && ! touch $d/x 2>/dev/null"
    )
    return subprocess.run(["unshare", "-m", "sh", "-c", probe], capture_output=True).returncode == 0


def run_readonly(
    readonly: list[Path],
    script: str,
    *args: str,
    cwd: Path | None = None,
    env: dict | None = None,
    timeout: float = 300,
    mounts: str = "",
) -> "subprocess.CompletedProcess":
    """Run the Python ``script`` (with ``args``) in a child process in which each of ``readonly`` is
    bind-mounted read-only (its own mount namespace: nothing changes for anyone else); ``mounts``:
    more shell commands run before it (e.g. a read-only tmpfs over /tmp)."""
    import shlex
    import sys

    binds = "".join(
        f"mount --bind {shlex.quote(str(p))} {shlex.quote(str(p))} && "
        f"mount -o remount,bind,ro {shlex.quote(str(p))} {shlex.quote(str(p))} && "
        for p in readonly
    )
    cmd = (
        f"{binds}{mounts}{' && ' if mounts else ''}exec {shlex.quote(sys.executable)} -c {shlex.quote(script)} "
        + " ".join(shlex.quote(a) for a in args)
    )
    return subprocess.run(
        ["unshare", "-m", "sh", "-c", cmd],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env if env is not None else child_env(),
    )


# ---- other tools' projects, small ----------------------------------------------------------------


def openpose_folders(root: Path, cameras: list[str], frames: int = 3) -> Path:
    """``root/<camera>_json/`` folders of OpenPose BODY_25 JSON, one person per frame."""
    import json

    for c, cam in enumerate(cameras):
        folder = root / f"{cam}_json"
        folder.mkdir(parents=True)
        for f in range(frames):
            pose = [v for j in range(25) for v in (100.0 + 5 * j + c, 80.0 + 3 * j + f, 0.9)]
            (folder / f"{cam}_{f:012d}_keypoints.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": pose}]})
            )
    return root


def anipose_project(root: Path, rig, frames: int = 4, config: str = "nesting = 1\n") -> Path:
    """An anipose project: ``config.toml``, one session with its calibration and a DeepLabCut CSV
    per camera (cameras renamed A, B, …, as anipose's default ``cam_regex`` finds them)."""
    import numpy as np
    import pandas as pd

    from mvbench.camera import Rig
    from mvbench import write_rig

    lettered = Rig([c.replace(name=chr(ord("A") + i)) for i, c in enumerate(rig.cameras)])
    (root / "session1" / "calibration").mkdir(parents=True)
    (root / "session1" / "pose-2d").mkdir()
    (root / "config.toml").write_text(config)
    write_rig(lettered, root / "session1" / "calibration" / "calibration.toml")
    parts = ["nose", "left_hip", "right_hip"]
    cols = pd.MultiIndex.from_product([["DLC_test"], parts, ["x", "y", "likelihood"]])
    for c, cam in enumerate(lettered.names):
        vals = np.tile([100.0 + c, 200.0, 0.9], (frames, len(parts)))
        pd.DataFrame(vals, columns=cols).to_csv(root / "session1" / "pose-2d" / f"trial1-cam{cam}.csv")
    return root


def pose2sim_trial(root: Path, rig, frames: int = 3) -> Path:
    """A Pose2Sim trial as Pose2Sim lays it out: ``Config.toml``, ``calibration/Calib.toml`` and
    ``pose/<camera>_json/`` OpenPose BODY_25 folders."""
    import numpy as np

    from mvbench.camera import Rig
    from mvbench import write_rig

    (root / "calibration").mkdir(parents=True)
    write_rig(
        Rig([c.replace(dist=np.zeros(4)) for c in rig.cameras]),
        root / "calibration" / "Calib.toml",
        format="pose2sim",
    )
    (root / "Config.toml").write_text("[project]\nframe_rate = 30\n[pose]\npose_model = 'BODY_25'\n")
    openpose_folders(root / "pose", rig.names, frames=frames)
    return root


def faststart_truncated(video, keep: float) -> int:
    """Rewrite ``video`` with its index first (``movflags=faststart``: the header declares every
    frame) and cut it to ``keep`` of its bytes, as a copy that stopped early; returns the frames it declares."""
    import av

    tmp = video.with_name("full.mp4")
    with (
        av.open(str(video)) as src,
        av.open(str(tmp), "w", format="mp4", options={"movflags": "faststart"}) as dst,
    ):
        s = src.streams.video[0]
        out = dst.add_stream_from_template(s)
        for pkt in src.demux(s):
            if pkt.dts is not None:
                pkt.stream = out
                dst.mux(pkt)
    data = tmp.read_bytes()
    tmp.unlink()
    video.write_bytes(data[: int(len(data) * keep)])
    from mvbench.video import frame_count

    return frame_count(video)
