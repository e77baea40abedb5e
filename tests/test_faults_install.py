"""A read-only install runs (issue 32): with the package on a read-only file system and no writable
home, numba's `cache=True` kernels failed at import ("cannot cache function …: no locator
available"). Now mvbench points numba at a folder in the temporary directory, or, where nothing at
all can be written, compiles without a disk cache — saying so in one line either way.

The install is a copy of the package, bind-mounted read-only in a child process's own mount
namespace (the tests run as root, whom file modes do not stop: a read-only mount does), with HOME
on the same read-only mount; for the no-cache case /tmp and /var/tmp are read-only too.
"""

from __future__ import annotations

import shutil
import tempfile
import textwrap
from pathlib import Path

import pytest

import mvbench
from faults_util import can_mount_readonly, child_env, run_readonly, write_tiny_cohort

pytestmark = pytest.mark.skipif(
    not can_mount_readonly(), reason="needs unshare -m and mount (a read-only bind mount)"
)

SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import mvbench
    from mvbench.cli import main
    from mvbench._eig4 import jacobi_min_eigvec4

    assert mvbench.__file__.startswith(sys.argv[1]), mvbench.__file__  # the read-only copy, not the checkout
    code = main(["validate", sys.argv[2]])
    M, V = np.diag([3.0, 1.0, 2.0, 4.0]), np.zeros((4, 4))
    print(json.dumps({"validate": code, "smallest": int(jacobi_min_eigvec4(M, V))}))
""")


def _install(root: Path) -> Path:
    """A copy of the package (no compiled caches) in ``root``, with an empty home beside it."""
    src = Path(mvbench.__file__).parent
    shutil.copytree(src, root / "mvbench", ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    (root / "home").mkdir()
    return root


def _env(install: Path, **extra) -> dict:
    env = child_env(HOME=str(install / "home"), PYTHONPATH=str(install), **extra)
    for key in ("XDG_CACHE_HOME", "NUMBA_CACHE_DIR", "TMPDIR"):
        if key not in extra:
            env.pop(key, None)
    return env


def _result(done):
    import json

    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_read_only_install_caches_kernels_in_a_temporary_folder(tmp_path):
    install = _install(tmp_path / "install")
    cohort = write_tiny_cohort(tmp_path / "cohort")
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    done = run_readonly(
        [install], SCRIPT, str(install), str(cohort), cwd=install, env=_env(install, TMPDIR=str(tmpdir))
    )
    assert _result(done) == {"validate": 0, "smallest": 1}
    folder = tmpdir / f"mvbench-numba-cache-{__import__('os').getuid()}"
    notes = [ln for ln in done.stderr.splitlines() if ln.startswith("mvbench: numba")]
    assert notes == [
        f"mvbench: numba cannot cache compiled kernels beside the installed package "
        f"({install / 'mvbench'}) or in {install / 'home' / '.cache' / 'numba'}; caching them in "
        f"{folder} (set NUMBA_CACHE_DIR to choose a folder)"
    ]
    assert "Traceback" not in done.stderr and "no locator" not in done.stderr
    assert list(folder.rglob("*jacobi_min_eigvec4*.nbi"))  # the kernel's cache went there …
    assert not list(install.rglob("__pycache__"))  # … and nothing into the read-only install


def test_nothing_writable_compiles_without_a_disk_cache(tmp_path):
    shm = Path("/dev/shm")
    if not shm.is_dir():
        pytest.skip("needs /dev/shm for the install while /tmp is read-only")
    import sys

    hidden = [
        p
        for p in (Path(sys.executable).absolute(), Path(__file__).resolve())
        if any(p.is_relative_to(d) for d in (Path("/tmp"), Path("/var/tmp")))
    ]
    if hidden:  # the read-only /tmp mounted over them would hide the interpreter or the tests
        pytest.skip(
            f"the checkout or its Python is under /tmp or /var/tmp ({hidden[0]}), which this test mounts over"
        )
    place = Path(tempfile.mkdtemp(prefix="mvbench-ro-", dir=shm))
    try:
        install = _install(place / "install")
        cohort = write_tiny_cohort(place / "cohort")
        done = run_readonly(
            [install, cohort],
            SCRIPT,
            str(install),
            str(cohort),
            cwd=install,
            env=_env(install),
            mounts="mount -t tmpfs -o ro,size=1m tmpfs /tmp && mount -t tmpfs -o ro,size=1m tmpfs /var/tmp",
        )
        assert _result(done) == {"validate": 0, "smallest": 1}
        notes = [ln for ln in done.stderr.splitlines() if ln.startswith("mvbench: ")]
        assert notes == [
            f"mvbench: nothing can be written for numba's cache of compiled kernels (the installed "
            f"package {install / 'mvbench'}, {install / 'home' / '.cache' / 'numba'}, a temporary "
            f"folder): kernels are compiled on every run (set NUMBA_CACHE_DIR to a writable folder to "
            f"keep them)"
        ]
        assert "Traceback" not in done.stderr
        assert not list(install.rglob("__pycache__"))
    finally:
        shutil.rmtree(place, ignore_errors=True)


def test_a_users_numba_cache_dir_is_left_alone(tmp_path):
    """NUMBA_CACHE_DIR set by the user: nothing is chosen, nothing said."""
    import subprocess
    import sys

    code = "import mvbench._kernel_cache as k, os; print(k.CHOSEN, os.environ['NUMBA_CACHE_DIR'])"
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=child_env(NUMBA_CACHE_DIR=str(tmp_path)),
        timeout=120,
    )
    assert done.returncode == 0 and done.stdout.split() == ["None", str(tmp_path)] and done.stderr == ""
