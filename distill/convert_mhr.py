"""Convert the official MHR assets to mvbench's ``.npz`` (:mod:`distill.mhr`); runnable standalone.

The official reader needs ``mhr`` + ``pymomentum-cpu`` (+ torch), and pymomentum publishes wheels
for CPython ≥ 3.12 only, so this file imports nothing from mvbench (nor anything else outside the
standard library, numpy and those packages) and runs in such an environment as it is::

    python3.12 -m venv mhr-env && mhr-env/bin/pip install mhr==1.0.1 pymomentum-cpu==0.1.114.post0 torch==2.8.0
    mhr-env/bin/python distill/convert_mhr.py ASSET_DIR --lod 1 --out mhr_lod1.npz \\
        [--sam3dbody SAM3DBODY_CKPT] [--check 8]

(``mvbench distill convert-mhr`` runs the same code where the official packages import.)
``ASSET_DIR`` holds ``compact_v6_1.model``, ``lod{N}.fbx``, ``corrective_blendshapes_lod{N}.npz``
and ``corrective_activation.npz`` (the gated download); ``lod{N}.glb`` may stand in for the first
two: the same character written by pymomentum's ``Character.save_gltf`` with its parameter
transform and blend shapes (pymomentum without the Autodesk FBX SDK cannot write FBX; the
parity check ``benchmarks/official_mhr.py`` writes its random official asset that way).

**pymomentum's C++ runtime.** ``Character.with_blend_shape``, which ``MHR.from_files`` calls,
crashes (SIGSEGV) unless the ``libstdc++`` bundled in the wheel (``pymomentum_cpu.libs/
libstdc++-pymomentum.so.6``) is loaded before the system's. Run as a script, this file re-executes
itself with that library in ``LD_PRELOAD`` when it exists and is not preloaded yet; called as a
library (:func:`convert`), it runs the conversion in such a child process. By hand, the line is
``LD_PRELOAD=mhr-env/lib/python3.12/site-packages/pymomentum_cpu.libs/libstdc++-pymomentum.so.6``.

The arrays are read from the official ``MHR`` module's own buffers — the ones its forward uses:
``character_torch.skeleton`` (offsets, pre-rotations, parents), ``parameter_transform`` (its 204
model-parameter columns; the 117 blendshape columns the official forward pads with zeros are
dropped), ``linear_blend_skinning`` (inverse bind pose as a skeleton state, the flattened skin
weights regrouped per vertex), ``blend_shape`` (base shape; the first 45 shape vectors are
identity, the next 72 expression), ``mesh.faces`` and ``pose_correctives_model.pose_dirs_predictor``
(sparse layer indices and weights; the final linear layer as ``[H, V, 3]`` components).

``--sam3dbody CKPT`` adds SAM 3D Body's keypoint map (sparse) and its scale / hand PCA buffers
(``s3d_*`` keys), so the MHR body needs no checkpoint at run time. ``--check N`` runs the official
forward on N random parameter sets and stores inputs and outputs (``check_*`` keys), which
``mvbench distill check-mhr OUT.npz`` compares with the JAX forward.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

if TYPE_CHECKING:
    from jaxtyping import Float, Int

N_IDENTITY, N_EXPRESSION = 45, 72
_S3D = (
    "scale_mean",
    "scale_comps",
    "hand_pose_mean",
    "hand_pose_comps",
    "hand_joint_idxs_left",
    "hand_joint_idxs_right",
)


def _np(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x)


def regroup_skinning(
    joint_idx: Int[np.ndarray, " n"],
    weights: Float[np.ndarray, " n"],
    vert_idx: Int[np.ndarray, " n"],
    n_vertices: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Flattened ``(joint, weight, vertex)`` triplets → ``[V, K]`` indices and weights (zero padded)."""
    joint_idx, weights, vert_idx = (np.asarray(a).reshape(-1) for a in (joint_idx, weights, vert_idx))
    order = np.argsort(vert_idx, kind="stable")
    v = vert_idx[order]
    counts = np.bincount(v, minlength=n_vertices)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(v)) - start[v]
    K = max(int(counts.max(initial=1)), 1)
    idx = np.zeros((n_vertices, K), np.int64)
    w = np.zeros((n_vertices, K), np.float32)
    idx[v, rank] = joint_idx[order]
    w[v, rank] = weights[order]
    return idx, w


def extract(model: Any, lod: int) -> dict:
    """Arrays of an official ``mhr.mhr.MHR`` module (see the module docstring)."""
    ct = model.character_torch
    sk, lbs, bs = ct.skeleton, ct.linear_blend_skinning, ct.blend_shape
    parents = _np(sk.joint_parents).astype(np.int64)
    J = parents.shape[0]
    parents = np.where((parents < 0) | (parents >= J), -1, parents)
    T = _np(ct.parameter_transform.parameter_transform).astype(np.float32)
    n_blend = N_IDENTITY + N_EXPRESSION
    shapes = _np(bs.shape_vectors).astype(np.float32)
    if shapes.shape[0] != n_blend:
        raise ValueError(f"expected {n_blend} blendshapes, got {shapes.shape[0]}")
    base = _np(bs.base_shape).astype(np.float32)
    V = base.shape[0]
    sidx, sw = regroup_skinning(
        _np(lbs.skin_indices_flattened), _np(lbs.skin_weights_flattened), _np(lbs.vert_indices_flattened), V
    )
    out = dict(
        parents=parents,
        joint_offsets=_np(sk.joint_translation_offsets).astype(np.float32),
        joint_prerotations=_np(sk.joint_prerotations).astype(np.float32),
        parameter_transform=T[:, : T.shape[1] - n_blend],
        inverse_bind_pose=_np(lbs.inverse_bind_pose).astype(np.float32),
        skin_indices=sidx,
        skin_weights=sw,
        base_shape=base,
        identity_basis=shapes[:N_IDENTITY],
        expression_basis=shapes[N_IDENTITY:],
        faces=_np(ct.mesh.faces).astype(np.int64),
        lod=np.int64(lod),
    )
    pc = model.pose_correctives_model
    if pc is not None:
        sparse, dense = pc.pose_dirs_predictor[0], pc.pose_dirs_predictor[2]
        W = _np(dense.weight).astype(np.float32)  # [V·3, H]
        out["corr_indices"] = _np(sparse.sparse_indices).astype(np.int64)
        out["corr_weights"] = _np(sparse.sparse_weight).astype(np.float32)
        out["corr_components"] = np.ascontiguousarray(W.T.reshape(W.shape[1], V, 3))
    return out


def sam3dbody_arrays(path: str | os.PathLike) -> dict:
    """Keypoint map (sparse) and ``s3d_*`` buffers from a SAM 3D Body checkpoint (safetensors or torch)."""
    p = Path(path)
    if p.suffix == ".safetensors":
        from safetensors.numpy import load_file

        sd = dict(load_file(str(p)))
    else:
        import torch

        obj = torch.load(str(p), map_location="cpu", weights_only=True)
        for key in ("state_dict", "model"):
            if isinstance(obj, dict) and isinstance(obj.get(key), dict):
                obj = obj[key]
        sd = {k: _np(v) for k, v in obj.items() if hasattr(v, "detach")}
    for pre in ("module.", "model."):
        if sd and all(k.startswith(pre) for k in sd):
            sd = {k[len(pre) :]: v for k, v in sd.items()}
    out = {f"s3d_{n}": np.asarray(sd[f"head_pose.{n}"]) for n in _S3D}
    km = np.asarray(sd["head_pose.keypoint_mapping"], np.float32)
    r, c = np.nonzero(km)
    out.update(
        kp_rows=r.astype(np.int64),
        kp_cols=c.astype(np.int64),
        kp_weights=km[r, c],
        n_keypoints=np.int64(km.shape[0]),
    )
    return out


def official_check(model: Any, n: int, seed: int = 0) -> dict:
    """Official forward on ``n`` random parameter sets: inputs and outputs (cm)."""
    import torch

    rng = np.random.default_rng(seed)
    P = model.character_torch.parameter_transform.parameter_transform.shape[1] - N_IDENTITY - N_EXPRESSION
    ident = rng.normal(0, 1.0, (n, N_IDENTITY)).astype(np.float32)
    theta = rng.normal(0, 0.3, (n, P)).astype(np.float32)
    theta[:, :3] = rng.normal(0, 10.0, (n, 3))
    theta[:, P - 68 :] = rng.normal(0, 0.1, (n, 68))
    expr = rng.normal(0, 0.5, (n, N_EXPRESSION)).astype(np.float32)
    with torch.no_grad():
        verts, skel = model(torch.from_numpy(ident), torch.from_numpy(theta), torch.from_numpy(expr))
    return dict(
        check_identity=ident,
        check_model_params=theta,
        check_expression=expr,
        check_vertices=_np(verts).astype(np.float32),
        check_joints=_np(skel)[..., :3].astype(np.float32),
    )


def bundled_libstdcxx() -> Path | None:
    """pymomentum's bundled ``libstdc++`` (``pymomentum_*.libs/libstdc++*.so*`` beside the package),
    or None where pymomentum is not installed or bundles none. Imports nothing."""
    try:
        spec = importlib.util.find_spec("pymomentum")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    site = Path(list(spec.submodule_search_locations)[0]).parent
    libs = sorted(site.glob("pymomentum*.libs/libstdc++*.so*"))
    return libs[0] if libs else None


def preload_env(environ: dict[str, str] | None = None) -> dict[str, str] | None:
    """The environment to re-run in with pymomentum's ``libstdc++`` first in ``LD_PRELOAD``, or None
    when there is nothing to do (no bundled library, or it is preloaded already)."""
    env = dict(os.environ if environ is None else environ)
    lib = bundled_libstdcxx()
    if lib is None:
        return None
    current = [p for p in env.get("LD_PRELOAD", "").replace(":", " ").split() if p]
    if any(Path(p).name == lib.name for p in current):
        return None
    env["LD_PRELOAD"] = " ".join([str(lib)] + current)
    return env


def _cli_args(asset_dir, lod, out, sam3dbody, check) -> list[str]:
    args = [str(asset_dir), "--lod", str(lod), "--out", str(out), "--check", str(check)]
    return args + (["--sam3dbody", str(sam3dbody)] if sam3dbody else [])


def load_official(asset_dir: str | os.PathLike, lod: int = 1) -> Any:
    """The official ``mhr.mhr.MHR`` (CPU) of an asset folder: ``MHR.from_files`` on the FBX and
    model files, or the same steps on a ``lod{N}.glb`` (module docstring)."""
    from mhr import mhr as official
    import torch

    folder, cpu = Path(asset_dir), torch.device("cpu")
    if (folder / f"lod{lod}.fbx").is_file() or not (folder / f"lod{lod}.glb").is_file():
        return official.MHR.from_files(folder=folder, device=cpu, lod=lod, wants_pose_correctives=True)
    import pymomentum.geometry as pym_geometry

    character = pym_geometry.Character.load_gltf(str(folder / f"lod{lod}.glb"))
    n_blend = N_IDENTITY + N_EXPRESSION
    if character.blend_shape is None or character.blend_shape.n_shapes != n_blend:
        raise ValueError(f"{folder / f'lod{lod}.glb'}: expected {n_blend} blend shapes")
    if not all(n.startswith("blend_") for n in character.parameter_transform.names[-n_blend:]):
        character = character.with_blend_shape(character.blend_shape)
    official.set_blendshape_parameter_sets(character)
    return official.MHR._create_model(
        character,
        str(folder / f"corrective_blendshapes_lod{lod}.npz"),
        str(folder / "corrective_activation.npz"),
        cpu,
    )


def write_npz(out: str | os.PathLike, arrays: dict) -> Path:
    """Write ``arrays`` with the asset's format keys to ``out`` atomically (temp file + rename)."""
    arrays = dict(arrays, format=np.asarray("mhr-npz"), format_version=np.int64(1))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, out)
    return out


def convert_model(
    model: Any, lod: int, out: str | os.PathLike, sam3dbody: str | os.PathLike | None = None, check: int = 0
) -> Path:
    """Write an official ``MHR`` module's arrays (+ SAM 3D Body's buffers, + ``check`` official
    forwards) to ``out``. Returns ``out``."""
    arrays = extract(model, lod)
    if sam3dbody:
        arrays.update(sam3dbody_arrays(sam3dbody))
    if check:
        arrays.update(official_check(model, check))
    return write_npz(out, arrays)


def convert(
    asset_dir: str | os.PathLike,
    lod: int = 1,
    out: str | os.PathLike = "mhr_lod1.npz",
    sam3dbody: str | os.PathLike | None = None,
    check: int = 0,
) -> Path:
    """Read the official assets in ``asset_dir`` and write ``out`` (atomically). Returns ``out``.

    Where pymomentum's ``libstdc++`` is not preloaded in this process, the conversion runs in a
    child process that preloads it (module docstring)."""
    env = preload_env()
    if env is not None:
        cmd = [
            sys.executable,
            str(Path(__file__).resolve()),
            *_cli_args(asset_dir, lod, out, sam3dbody, check),
        ]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or [
                f"exit status {done.returncode}"
            ]
            raise RuntimeError(f"convert_mhr failed on {asset_dir}: {tail[0]}")
        return Path(out)
    return convert_model(load_official(asset_dir, lod), lod, out, sam3dbody, check)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Convert the official MHR assets to mvbench's npz.")
    ap.add_argument("asset_dir")
    ap.add_argument("--lod", type=int, default=1)
    ap.add_argument("--out", default=None, help="default: mhr_lod{LOD}.npz")
    ap.add_argument(
        "--sam3dbody", default=None, help="SAM 3D Body checkpoint: add its keypoint map and PCA buffers"
    )
    ap.add_argument(
        "--check", type=int, default=8, help="random official forwards stored for `mvbench distill check-mhr`"
    )
    a = ap.parse_args(argv)
    out = convert(a.asset_dir, a.lod, a.out or f"mhr_lod{a.lod}.npz", a.sam3dbody, a.check)
    print(f"wrote {out}")
    return 0


def reexec_with_preload() -> None:
    """Replace this process by the same command with pymomentum's ``libstdc++`` preloaded, if needed."""
    env = preload_env()
    if env is not None:
        sys.stdout.flush()
        os.execve(sys.executable, [sys.executable, *sys.argv], env)


if __name__ == "__main__":
    # run as `python distill/convert_mhr.py`, this folder is sys.path[0], and its mhr.py (the JAX
    # model) would shadow the official `mhr` package
    here = Path(__file__).resolve().parent
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != here]
    reexec_with_preload()
    sys.exit(main())
