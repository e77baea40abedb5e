"""The parity check against the official MHR and SAM 3D Body code (``benchmarks/official_mhr.py``).

Opt-in: it needs a Python ≥ 3.12 environment with the official packages (~7 GB,
``benchmarks/official_mhr.sh`` builds it). Run it with
``MVBENCH_OFFICIAL_VENV=PATH pytest -m official tests/test_official_parity.py``; without the variable
every test here is skipped. What runs in the normal suite instead: the gimbal-lock case
(``test_rotations.py``), both camera centres and the joint-rotation frame (``test_sam3dbody.py``)
and convert_mhr's preload (``test_mhr.py``), against closed forms and scipy.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
from pathlib import Path

import jax
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_VENV = os.environ.get("MVBENCH_OFFICIAL_VENV", "")
OFFICIAL_PY = Path(_VENV) / "bin" / "python" if _VENV else None

pytestmark = [
    pytest.mark.official,
    pytest.mark.skipif(
        OFFICIAL_PY is None or not OFFICIAL_PY.is_file(),
        reason="set MVBENCH_OFFICIAL_VENV to the Python ≥ 3.12 environment benchmarks/official_mhr.sh "
        "builds (official mhr, pymomentum-cpu, torch, sam3d; ~7 GB)",
    ),
]


def _clean_env() -> dict[str, str]:
    """This environment without LD_PRELOAD: the scripts must set pymomentum's preload themselves."""
    return {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}


def _script():
    spec = importlib.util.spec_from_file_location("official_mhr", ROOT / "benchmarks" / "official_mhr.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("official")
    subprocess.run(
        [str(OFFICIAL_PY), "-W", "ignore", str(ROOT / "benchmarks" / "official_mhr.py"), "official", str(d)],
        env=_clean_env(),
        check=True,
        timeout=900,
        cwd=ROOT,
    )
    return d


def test_mhr_forward_and_head_match_the_official_code(work):
    om = _script()
    with np.load(work / "official.npz", allow_pickle=False) as z:
        ref = {k: np.asarray(z[k]) for k in z.files}
    with jax.enable_x64(True):
        mhr_rows = {q: (f32, f64) for q, f32, f64, _ in om.compare_mhr(work, ref)}
        head = {q: v for q, v, _ in om.compare_head(work, ref)}
    for q in ("vertices", "joints", "joint rotations", "corrective offsets"):
        assert mhr_rows[q][0] <= 1e-5 and mhr_rows[q][1] <= 1e-7, (q, mhr_rows[q])
    for centre in ("image", "intrinsics"):  # SAM 3D Body's two settings, each against its own
        assert head[f"[{centre}] 2D keypoints (70)"] <= 1e-3
        assert head[f"[{centre}] camera translation"] <= 1e-5
    assert head["  of which the 2 poses at gimbal lock"] <= 1e-5
    assert head["joint rotations vs diag(1,−1,−1)·R_official"] <= 1e-5
    assert head["joint rotations vs R_official (unflipped)"] > 1.0
    assert head["camera translation, image against intrinsics centre (the setting's effect)"] > 100.0  # mm


def test_convert_mhr_runs_as_documented_and_check_mhr_reads_it(work):
    from distill.mhr import check_against_official

    out = work / "converted.npz"
    r = subprocess.run(
        [
            str(OFFICIAL_PY),
            "-W",
            "ignore",
            "distill/convert_mhr.py",
            str(work / "glb"),
            "--lod",
            "1",
            "--out",
            str(out),
            "--check",
            "8",
        ],
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    res = check_against_official(out)
    assert res["n"] == 8 and max(res["max_vertex_cm"], res["max_joint_cm"]) <= 1e-3, res
    # called as a library in that environment (what `mvbench distill convert-mhr` does there)
    lib_out = work / "converted_lib.npz"
    code = (
        "import importlib.util, sys; s = importlib.util.spec_from_file_location('c', sys.argv[1]); "
        "m = importlib.util.module_from_spec(s); s.loader.exec_module(m); m.convert(sys.argv[2], 1, sys.argv[3], check=2)"
    )
    subprocess.run(
        [
            str(OFFICIAL_PY),
            "-W",
            "ignore",
            "-c",
            code,
            str(ROOT / "distill" / "convert_mhr.py"),
            str(work / "glb"),
            str(lib_out),
        ],
        env=_clean_env(),
        check=True,
        timeout=900,
        cwd=work,
    )
    assert check_against_official(lib_out)["n"] == 2
