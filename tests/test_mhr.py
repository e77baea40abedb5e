"""MHR in JAX (distill.mhr) against an independent numpy implementation of the official equations.

The reference (``mhr_reference_forward`` in ``tests/helpers.py``) is written from the official
``mhr`` package and ``pymomentum.torch.character`` (read, not copied): quaternion composition for the
skeleton (momentum's skeleton state), 4 × 4 homogeneous matrices for skinning, a dense corrective
matrix (as ``SparseLinear`` builds it), and a Python loop over joints — a different route to the
same numbers.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from distill import mhr

from helpers import mhr_reference_forward


@pytest.fixture(autouse=True)
def _x64():
    """float64 for the exactness comparisons, without changing the process-wide default."""
    with jax.enable_x64(True):
        yield


def _random_inputs(a, seed):
    rng = np.random.default_rng(seed)
    P = a["parameter_transform"].shape[1]
    theta = rng.normal(0, 0.4, P)
    theta[:3] = rng.normal(0, 5.0, 3)
    theta[-12:] = rng.normal(0, 0.2, 12)
    return (
        rng.normal(size=a["identity_basis"].shape[0]),
        theta,
        rng.normal(size=a["expression_basis"].shape[0]),
    )


@pytest.fixture(scope="module")
def small():
    return mhr.make_synthetic_asset(
        seed=3, sizes=mhr.SyntheticSizes(n_joints=12, n_vertices=240), dtype=np.float64
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_forward_matches_numpy_reference(small, seed):
    asset = mhr.make_asset(small, dtype=jnp.float64)
    beta, theta, psi = _random_inputs(small, seed)
    out = mhr.forward(asset, jnp.asarray(beta), jnp.asarray(theta), jnp.asarray(psi))
    v_ref, j_ref = mhr_reference_forward(small, beta, theta, psi)
    np.testing.assert_allclose(np.asarray(out.vertices), v_ref, atol=1e-5, rtol=0)
    np.testing.assert_allclose(np.asarray(out.joints), j_ref, atol=1e-5, rtol=0)
    # the correctives do something here (the comparison is not vacuous)
    v_nc, _ = mhr_reference_forward(small, beta, theta, psi, correctives=False)
    assert np.abs(v_ref - v_nc).max() > 0.1
    out_nc = mhr.forward(asset, jnp.asarray(beta), jnp.asarray(theta), jnp.asarray(psi), correctives=False)
    np.testing.assert_allclose(np.asarray(out_nc.vertices), v_nc, atol=1e-5, rtol=0)


def test_rest_pose_is_base_shape(small):
    """Zero parameters: the bind pose undoes the rest skeleton, so vertices = base shape."""
    asset = mhr.make_asset(small, dtype=jnp.float64)
    P = small["parameter_transform"].shape[1]
    out = mhr.forward(asset, jnp.zeros(45), jnp.zeros(P), jnp.zeros(72))
    np.testing.assert_allclose(np.asarray(out.vertices), small["base_shape"], atol=1e-9)


def test_asset_roundtrip_and_jit_grad(small, tmp_path):
    path = tmp_path / "mhr_small.npz"
    mhr.save_asset(small, path)
    asset = mhr.load_asset(path, dtype=jnp.float64)
    assert asset.has_correctives and asset.n_keypoints == 308
    beta, theta, psi = _random_inputs(small, 5)

    def loss(th):
        o = mhr.forward(asset, jnp.asarray(beta), th, jnp.asarray(psi))
        return jnp.sum(mhr.keypoints(asset, o.vertices, o.joints) ** 2)

    g = jax.jit(jax.grad(loss))(jnp.asarray(theta))
    # finite differences on a few coordinates
    rng = np.random.default_rng(0)
    for i in rng.choice(theta.size, 5, replace=False):
        e = np.zeros_like(theta)
        e[i] = 1e-6
        fd = (loss(jnp.asarray(theta + e)) - loss(jnp.asarray(theta - e))) / 2e-6
        np.testing.assert_allclose(float(g[i]), float(fd), rtol=1e-4, atol=1e-4)
    no_corr = mhr.load_asset(path, correctives=False)
    assert not no_corr.has_correctives


def test_load_rejects_bad_asset(small, tmp_path):
    from mvbench.errors import InputError

    bad = dict(small)
    bad["skin_indices"] = bad["skin_indices"] + 100
    mhr.save_asset(bad, tmp_path / "bad.npz")
    with pytest.raises(InputError, match="skin index past the joints"):
        mhr.load_asset(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="not an MHR asset"):
        mhr.load_asset(tmp_path / "other.npz")


def _official_like(a: dict):
    """An object with the attribute paths of the official ``mhr.mhr.MHR`` module that convert_mhr reads
    (numpy arrays in place of torch buffers): flattened skinning, blendshape columns in the transform."""
    from types import SimpleNamespace as NS

    V, K = a["skin_indices"].shape
    keep = a["skin_weights"] > 0
    vert = np.repeat(np.arange(V), K).reshape(V, K)[keep]
    perm = np.random.default_rng(0).permutation(vert.size)  # any order of triplets
    T = np.concatenate([a["parameter_transform"], np.zeros((a["parameter_transform"].shape[0], 117))], 1)
    ct = NS(
        skeleton=NS(
            joint_parents=np.asarray(a["parents"]),
            joint_translation_offsets=a["joint_offsets"],
            joint_prerotations=a["joint_prerotations"],
        ),
        parameter_transform=NS(parameter_transform=T),
        linear_blend_skinning=NS(
            inverse_bind_pose=a["inverse_bind_pose"],
            skin_indices_flattened=a["skin_indices"][keep][perm],
            skin_weights_flattened=a["skin_weights"][keep][perm],
            vert_indices_flattened=vert[perm],
        ),
        blend_shape=NS(
            shape_vectors=np.concatenate([a["identity_basis"], a["expression_basis"]]),
            base_shape=a["base_shape"],
        ),
        mesh=NS(faces=a["faces"]),
    )
    H = a["corr_components"].shape[0]
    layers = [
        NS(sparse_indices=a["corr_indices"], sparse_weight=a["corr_weights"]),
        None,
        NS(weight=a["corr_components"].reshape(H, -1).T),
    ]
    return NS(character_torch=ct, pose_correctives_model=NS(pose_dirs_predictor=layers))


def test_convert_extract_reproduces_the_asset(small, tmp_path):
    from distill.convert_mhr import extract

    a = dict(small)
    a["parents"] = np.asarray(a["parents"])
    arrays = extract(_official_like(a), lod=1)
    assert arrays["parameter_transform"].shape == small["parameter_transform"].shape
    mhr.save_asset(arrays, tmp_path / "conv.npz")
    conv = mhr.load_asset(tmp_path / "conv.npz", dtype=jnp.float64)
    orig = mhr.make_asset(small, dtype=jnp.float64)
    beta, theta, psi = _random_inputs(small, 9)
    args = (jnp.asarray(beta), jnp.asarray(theta), jnp.asarray(psi))
    np.testing.assert_allclose(
        np.asarray(mhr.forward(conv, *args).vertices),
        np.asarray(mhr.forward(orig, *args).vertices),
        atol=1e-5,
    )


def test_check_mhr_cli(small, tmp_path):
    from typer.testing import CliRunner

    from mvbench.cli import app

    a = dict(small)
    rng = np.random.default_rng(1)
    ins = [_random_inputs(small, s) for s in range(3)]
    outs = [mhr_reference_forward(small, *x) for x in ins]
    a.update(
        check_identity=np.stack([x[0] for x in ins]),
        check_model_params=np.stack([x[1] for x in ins]),
        check_expression=np.stack([x[2] for x in ins]),
        check_vertices=np.stack([o[0] for o in outs]),
        check_joints=np.stack([o[1] for o in outs]),
    )
    mhr.save_asset(a, tmp_path / "ok.npz")
    r = CliRunner().invoke(app, ["distill", "check-mhr", str(tmp_path / "ok.npz")])
    assert r.exit_code == 0 and "OK" in r.output, r.output
    a["check_vertices"] = a["check_vertices"] + rng.normal(0, 0.01, a["check_vertices"].shape)
    mhr.save_asset(a, tmp_path / "bad.npz")
    r = CliRunner().invoke(app, ["distill", "check-mhr", str(tmp_path / "bad.npz")])
    assert r.exit_code == 1 and "MISMATCH" in r.output


def test_check_mhr_refuses_a_file_that_is_no_asset(tmp_path, capsys):
    """A text file, a missing file, an npz that is no MHR asset: one line naming the file, exit 2."""
    from mvbench.cli import main

    (tmp_path / "notes.npz").write_text("not an archive")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    cases = {"notes.npz": "not an .npz file", "missing.npz": "No such file", "other.npz": "not an MHR asset"}
    for name, words in cases.items():
        assert main(["distill", "check-mhr", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(tmp_path / name) in err[0] and words in err[0], err


def test_convert_mhr_cli_without_official_packages(tmp_path, capsys):
    """Here (Python 3.11, no pymomentum) the command says where to run the standalone script."""
    from mvbench.cli import main

    try:
        import mhr.mhr  # noqa: F401

        pytest.skip("the official packages are installed here")
    except ImportError:
        pass
    code = main(["distill", "convert-mhr", str(tmp_path), "--lod", "1", "--out", str(tmp_path / "x.npz")])
    assert code == 2 and "convert_mhr.py standalone" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


@pytest.fixture()
def fake_pymomentum(tmp_path):
    """A site folder with a ``pymomentum`` package bundling a ``libstdc++`` (the system's, copied, so
    that it can be preloaded) and an ``mhr`` whose import prints the LD_PRELOAD it runs under."""
    import shutil

    site = tmp_path / "site"
    (site / "pymomentum").mkdir(parents=True)
    (site / "pymomentum" / "__init__.py").write_text("")
    (site / "pymomentum_cpu.libs").mkdir()
    system = next(
        p
        for p in (
            "/usr/lib/x86_64-linux-gnu/libstdc++.so.6",
            "/usr/lib64/libstdc++.so.6",
            "/usr/lib/libstdc++.so.6",
        )
        if os.path.exists(p)
    )
    lib = site / "pymomentum_cpu.libs" / "libstdc++-pymomentum.so.6"
    shutil.copy(system, lib)
    (site / "mhr").mkdir()
    (site / "mhr" / "__init__.py").write_text("")
    (site / "mhr" / "mhr.py").write_text(
        "import os, sys\nprint('LD_PRELOAD=' + os.environ.get('LD_PRELOAD', ''))\nsys.exit(3)\n"
    )
    return site, lib


def test_convert_mhr_preloads_pymomentums_libstdcxx(fake_pymomentum, tmp_path, monkeypatch):
    """Run as documented, the script re-executes itself with the bundled libstdc++ first in
    LD_PRELOAD (and imports the official ``mhr``, not distill/mhr.py beside it); called as a library
    it converts in such a child; nothing to do where the library is preloaded or absent."""
    import subprocess
    import sys

    from distill import convert_mhr

    site, lib = fake_pymomentum
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env["PYTHONPATH"] = str(site)
    script = Path(convert_mhr.__file__)
    r = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "assets"), "--out", str(tmp_path / "x.npz")],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 3, r.stderr
    assert r.stdout.strip() == f"LD_PRELOAD={lib}"

    monkeypatch.syspath_prepend(str(site))
    assert convert_mhr.bundled_libstdcxx() == lib
    assert convert_mhr.preload_env({})["LD_PRELOAD"] == str(lib)
    assert convert_mhr.preload_env({"LD_PRELOAD": "/x/a.so"})["LD_PRELOAD"] == f"{lib} /x/a.so"
    assert convert_mhr.preload_env({"LD_PRELOAD": str(lib)}) is None
    monkeypatch.setenv("PYTHONPATH", str(site))
    monkeypatch.delenv("LD_PRELOAD", raising=False)
    with pytest.raises(RuntimeError, match=re.escape(f"LD_PRELOAD={lib}")):
        convert_mhr.convert(tmp_path / "assets", out=tmp_path / "y.npz")
    assert not (tmp_path / "y.npz").exists()
