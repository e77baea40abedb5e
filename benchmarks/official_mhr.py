"""The project's MHR forward and SAM 3D Body head against the official code, on random official assets.

Two halves, two interpreters (``benchmarks/official_mhr.sh`` builds the environment and runs both;
``docs/official_parity.md`` has the figures and what each row compares)::

    OFFICIAL_PY benchmarks/official_mhr.py official DIR   # Python ≥ 3.12: pymomentum-cpu, mhr, torch, sam3d, roma
    .venv/bin/python benchmarks/official_mhr.py compare DIR    # the project's JAX code; prints the table

``official`` builds a random 127-joint MHR in memory with pymomentum's bindings and the official
``MHR`` and pose-corrective modules (a joint chain 81 deep, pre-rotations anywhere, skeletal scales
compounding to ~2¹², nonzero correctives), runs the official forward in float32 and float64, and
runs SAM 3D Body's ``MHRHead`` and ``PerspectiveHead`` (the copy vendored by the ``sam3d`` package)
end to end with random weights, an off-centre principal point and both settings of
``USE_INTRIN_CENTER``, two of the poses at exact gimbal lock of the global rotation. It writes
``DIR/official.npz`` (inputs and outputs), ``DIR/asset.npz`` (the model's arrays, read by
``distill/convert_mhr.py``'s extraction), ``DIR/head.npz`` (the heads' state dict, SAM 3D Body's
key names) and ``DIR/glb/`` (the same character as ``lod1.glb`` + corrective files, which
``distill/convert_mhr.py`` converts as it would the official download).

``compare`` runs the project's forward (:mod:`distill.mhr`), head and body
(:mod:`distill.sam3dbody_head`, :mod:`distill.sam3dbody`) on the same inputs and prints the table;
it exits 1 if MHR's float32 vertices or joints differ by more than 1e-5 relative or the head's 2D
keypoints by more than 1e-3 px.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import importlib.util
import sys
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
J, V, F, N_POSE_COLS, N_SCALE = 127, 1200, 2400, 130, 68
CHAIN, HEAD_CHAIN = 81, 20  # the deepest joint chain: the MHR stress asset, the head's human-like body
N_SETS, N_TOKENS, N_LOCKED, TOKEN_DIM = 16, 12, 2, 1024
IMAGE_WH = (1920, 1080)
K_FULL = np.array(
    [[1400.0, 0.0, 1100.5], [0.0, 1400.0, 470.25], [0.0, 0.0, 1.0]]
)  # principal point off-centre
CROP_HW = (256, 192)
MHR_REL_TOL, HEAD_PX_TOL = 1e-5, 1e-3
OFFICIAL_PACKAGES = ("pymomentum-cpu", "mhr", "torch", "sam3d", "roma", "numpy")


def _convert_mhr():
    """``distill/convert_mhr.py`` loaded by path: it runs without mvbench (and without jax)."""
    spec = importlib.util.spec_from_file_location("convert_mhr", ROOT / "distill" / "convert_mhr.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---- official half (Python ≥ 3.12) ----------------------------------------------------------------


def random_character(rng: np.random.Generator, chain: int):
    """A random 127-joint character with MHR's parameter layout (204 = 3 + 3 + 130 + 68), mesh, skin
    weights and 45 + 72 blend shapes, built with pymomentum's bindings; joints 0…chain−1 form one
    chain, the others hang off random earlier joints."""
    import pymomentum.geometry as g
    from mhr import mhr as official

    parents = np.array([-1] + list(range(chain - 1)) + [int(rng.integers(0, j)) for j in range(chain, J)])
    q = rng.normal(size=(J, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # uniform on SO(3): anywhere
    offsets = rng.normal(0.0, 4.0, (J, 3))
    joints = [
        g.Joint(f"joint{j:03d}", int(parents[j]), q[j].astype(np.float32), offsets[j].astype(np.float32))
        for j in range(J)
    ]
    skeleton = g.Skeleton(joints)
    P = 6 + N_POSE_COLS + N_SCALE
    T = np.zeros((7 * J, P), np.float32)
    T[0:3, 0:3] = np.eye(3)
    T[5, 3] = T[4, 4] = T[3, 5] = 1.0  # (θz, θy, θx) as SAM 3D Body writes them
    for j in range(1, J):
        for d in range(3, 6):
            cols = rng.choice(np.arange(6, 6 + N_POSE_COLS), size=int(rng.integers(1, 3)), replace=False)
            T[7 * j + d, cols] = rng.uniform(0.5, 1.5, len(cols)) * rng.choice([-1.0, 1.0], len(cols))
        if rng.random() < 0.2:
            T[7 * j + int(rng.integers(0, 3)), 6 + int(rng.integers(0, N_POSE_COLS))] = rng.uniform(0.5, 2.0)
        T[7 * j + 6, 6 + N_POSE_COLS + (j - 1) % N_SCALE] = rng.uniform(0.5, 1.5)
    pt = g.ParameterTransform([f"param{i:03d}" for i in range(P)], skeleton, T)
    bare = g.Character("random_mhr", skeleton, pt)
    rest = g.model_parameters_to_skeleton_state(bare, np.zeros(P, np.float32))[:, :3]
    verts = (rest[rng.integers(0, J, V)] + rng.normal(0.0, 3.0, (V, 3))).astype(np.float32)
    faces = rng.integers(0, V, (F, 3)).astype(np.int32)
    d = np.linalg.norm(verts[:, None] - rest[None], axis=-1)
    idx = np.argsort(d, axis=1)[:, :8]
    w = np.exp(-np.take_along_axis(d, idx, 1) / 4.0) + 1e-3
    w /= w.sum(1, keepdims=True)
    character = bare.with_mesh_and_skin_weights(
        g.Mesh(verts, faces), g.SkinWeights(idx.astype(np.int32), w.astype(np.float32))
    )
    n_shapes = official.NUM_IDENTITY_BLENDSHAPES + official.NUM_FACE_EXPRESSION_BLENDSHAPES
    shapes = rng.normal(0.0, 0.5, (n_shapes, V, 3))
    character = character.with_blend_shape(g.BlendShape.from_tensors(verts, shapes.astype(np.float32)))
    official.set_blendshape_parameter_sets(character)
    return character


def random_correctives(rng: np.random.Generator) -> tuple[dict, dict]:
    """The two corrective files' arrays: MHR's layer sizes (125 joints × 6D → 125 × 24 → V × 3), each
    joint's 6 features feeding its own 24 hidden units plus 1 % random extra connections."""
    n_in, n_hidden = 6 * (J - 2), 24 * (J - 2)
    mask = np.zeros((n_hidden, n_in), bool)
    for k in range(J - 2):
        mask[24 * k : 24 * (k + 1), 6 * k : 6 * (k + 1)] = True
    mask |= rng.random(mask.shape) < 0.01
    ij = np.stack(np.nonzero(mask)).astype(np.int64)
    activation = {
        "posedirs_sparse_mask": mask,
        "0.sparse_indices": ij,
        "0.sparse_weight": rng.normal(0.0, 1.0, ij.shape[1]).astype(np.float32),
    }
    return {"corrective_blendshapes": rng.normal(0.0, 0.05, (n_hidden, V, 3)).astype(np.float32)}, activation


def random_mhr(rng: np.random.Generator, chain: int, glb_dir: Path | None = None):
    """The official ``MHR`` module on :func:`random_character` with :func:`random_correctives`
    (and, with ``glb_dir``, the same asset written as an asset folder ``convert_mhr`` reads)."""
    import pymomentum.geometry as g
    import torch
    from mhr import mhr as official
    from mhr.io import load_pose_dirs_predictor

    character = random_character(rng, chain)
    blend, activation = random_correctives(rng)
    correctives = official.MHRPoseCorrectivesModel(
        load_pose_dirs_predictor(blend, activation, load_with_cuda=False)
    )
    if glb_dir is not None:
        glb_dir.mkdir(parents=True, exist_ok=True)
        g.Character.save_gltf(str(glb_dir / "lod1.glb"), character)
        np.savez(glb_dir / "corrective_blendshapes_lod1.npz", **blend)
        np.savez(glb_dir / "corrective_activation.npz", **activation)
    return official.MHR(character, correctives, device=torch.device("cpu"))


def random_inputs(rng: np.random.Generator) -> dict:
    """MHR inputs with large rotations and scales: half the sets compound to ~2¹² along the chain."""
    theta = np.zeros((N_SETS, 6 + N_POSE_COLS + N_SCALE))
    theta[:, 0:3] = rng.normal(0.0, 30.0, (N_SETS, 3))
    theta[:, 3:6] = rng.uniform(-np.pi, np.pi, (N_SETS, 3))
    theta[:, 6 : 6 + N_POSE_COLS] = rng.normal(0.0, 1.2, (N_SETS, N_POSE_COLS))
    scale = rng.normal(0.0, 0.3, (N_SETS, N_SCALE))
    scale[N_SETS // 2 :] = 0.15 + rng.normal(0.0, 0.03, (N_SETS - N_SETS // 2, N_SCALE))
    theta[:, 6 + N_POSE_COLS :] = scale
    return {
        "identity": rng.normal(0.0, 1.0, (N_SETS, 45)).astype(np.float32),
        "theta": theta.astype(np.float32),
        "expression": rng.normal(0.0, 0.5, (N_SETS, 72)).astype(np.float32),
    }


def official_forward(model, inputs: dict, dtype) -> dict:
    """Vertices, joints, joint rotations and scales, corrective offsets (cm) of the official forward."""
    import roma
    import torch

    model = model.to(dtype)
    b, t, e = (torch.from_numpy(inputs[k]).to(dtype) for k in ("identity", "theta", "expression"))
    with torch.no_grad():
        verts, skel = model(b, t, e)
        pad = torch.zeros(t.shape[0], 45 + 72, dtype=dtype)
        jp = model.character_torch.model_parameters_to_joint_parameters(torch.cat([t, pad], 1))
        corr = model.pose_correctives_model(jp)
        rots = roma.unitquat_to_rotmat(skel[..., 3:7])
    return {
        "vertices": verts.numpy(),
        "joints": skel[..., :3].numpy(),
        "rotations": rots.numpy(),
        "scales": skel[..., 7].numpy(),
        "correctives": corr.numpy(),
    }


def _official_heads(model):
    """SAM 3D Body's ``mhr_head`` and ``camera_head`` modules as vendored by ``sam3d`` (the package's
    own ``__init__``, which loads the estimator and its detector stack, is skipped); ``MHRHead``
    gets ``model`` where it would load the MHR assets."""
    spec = importlib.util.find_spec("sam3d")
    vendored = Path(spec.submodule_search_locations[0]) / "third_party" / "meta"
    pkg = types.ModuleType("sam_3d_body")
    pkg.__path__ = [str(vendored / "sam_3d_body")]
    sys.modules["sam_3d_body"] = pkg
    sys.path.insert(0, str(vendored))
    from sam_3d_body.models.heads import camera_head, mhr_head

    mhr_head.MOMENTUM_ENABLED = True
    mhr_head.MHR = types.SimpleNamespace(from_files=lambda **kwargs: model)
    return mhr_head, camera_head


def run_heads(model, rng: np.random.Generator) -> tuple[dict, dict]:
    """Random-weight heads end to end: ``(state dict, inputs and outputs)``."""
    import torch

    mhr_head, camera_head = _official_heads(model)
    torch.manual_seed(int(rng.integers(1 << 31)))
    pose = mhr_head.MHRHead(input_dim=TOKEN_DIM, mlp_depth=2, mhr_model_path="", mlp_channel_div_factor=1)
    cam = camera_head.PerspectiveHead(
        input_dim=TOKEN_DIM, img_size=(512, 512), mlp_depth=2, mlp_channel_div_factor=1
    )
    hand0 = pose.get_zero_pose_init()[0, 6:60].numpy()  # a plausible hand mean: 6D identities, (0, 1)
    km = np.zeros((308, V + J), np.float32)
    for r in range(308):
        km[r, rng.choice(V + J, 3, replace=False)] = rng.dirichlet(np.ones(3))
    perm = rng.permutation(np.arange(62, 116))
    # a body of human size (scales near 1) in front of the camera, so that its 2D keypoints are image pixels
    buffers = {
        "scale_mean": rng.normal(0.0, 0.01, 68),
        "scale_comps": rng.normal(0.0, 0.02, (28, 68)),
        "hand_pose_mean": hand0 + rng.normal(0.0, 0.1, 54),
        "hand_pose_comps": rng.normal(0.0, 0.3, (54, 54)),
        "hand_joint_idxs_left": perm[:27],
        "hand_joint_idxs_right": perm[27:],
        "keypoint_mapping": km,
    }
    with torch.no_grad():
        for name, value in buffers.items():
            kind = torch.long if name.startswith("hand_joint") else torch.float32
            setattr(pose, name, torch.nn.Parameter(torch.as_tensor(value, dtype=kind), requires_grad=False))
        pose.proj.layers[-2].weight.mul_(3.0)  # large joint rotations
        cam.proj.layers[-2].weight.mul_(0.05)
        init_pose = pose.get_zero_pose_init() + 0.05 * torch.randn(1, pose.npose)
        init_cam = torch.tensor([[-2.3, 0.05, -0.02]])
        x = torch.randn(N_TOKENS, TOKEN_DIM)
        raw_pose = pose.proj(x) + init_pose
        raw_cam = cam(x, init_estimate=init_cam.expand(N_TOKENS, -1))
        used = raw_pose.clone()  # the last poses at exact gimbal lock: R00 = R10 = 0
        for i, s in zip(range(N_TOKENS - N_LOCKED, N_TOKENS), (1.3, -0.8)):
            used[i, 0:6] = torch.tensor([0.0, 0.0, s, 0.7, -0.4, 0.25])
        init_used = used - pose.proj(x)
        used = pose.proj(x) + init_used
        out = pose(x, init_estimate=init_used)
        h = rng.uniform(300.0, 800.0, N_TOKENS)
        centre = np.stack(
            [rng.uniform(300, IMAGE_WH[0] - 300, N_TOKENS), rng.uniform(200, IMAGE_WH[1] - 200, N_TOKENS)], 1
        )
        box = np.concatenate([centre - np.stack([0.375 * h, 0.5 * h], 1), np.stack([0.75 * h, h], 1)], 1)
        res = {
            "tokens": x.numpy(),
            "raw_pose": raw_pose.numpy(),
            "raw_cam": raw_cam.numpy(),
            "raw_used": used.numpy(),
            "box": box,
            "K": K_FULL,
            "image_wh": np.asarray(IMAGE_WH),
            "model_params": out["mhr_model_params"].numpy(),
            "keypoints_3d": out["pred_keypoints_3d"].numpy(),
            "vertices": out["pred_vertices"].numpy(),
            "joints": out["pred_joint_coords"].numpy(),
            "rotations": out["joint_global_rots"].numpy(),
        }
        n = N_TOKENS
        args = (
            torch.as_tensor(centre, dtype=torch.float32),
            torch.as_tensor(box[:, 2], dtype=torch.float32),
            torch.as_tensor(np.tile(IMAGE_WH, (n, 1)), dtype=torch.float32),
            torch.as_tensor(np.tile(K_FULL, (n, 1, 1)), dtype=torch.float32),
        )
        for mode, intrin in (("image", False), ("intrinsics", True)):
            proj = cam.perspective_projection(
                out["pred_keypoints_3d"], raw_cam, *args, use_intrin_center=intrin
            )
            res[f"cam_t_{mode}"] = proj["pred_cam_t"].numpy()
            res[f"keypoints_2d_{mode}"] = proj["pred_keypoints_2d"].numpy()
    sd = {f"head_pose.{k}": v.numpy() for k, v in pose.state_dict().items() if not k.startswith("mhr.")}
    sd.update({f"head_camera.{k}": v.numpy() for k, v in cam.state_dict().items()})
    sd.update({"init_pose.weight": init_pose.numpy(), "init_camera.weight": init_cam.numpy()})
    return sd, res


def official(out: Path, seed: int = 0) -> None:
    import torch

    conv = _convert_mhr()
    conv.reexec_with_preload()
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    model = random_mhr(rng, CHAIN, out / "glb")
    conv.write_npz(out / "asset.npz", conv.extract(model, lod=1))
    inputs = random_inputs(rng)
    head_model = random_mhr(rng, HEAD_CHAIN)
    conv.write_npz(out / "head_asset.npz", conv.extract(head_model, lod=1))
    sd, heads = run_heads(head_model, rng)
    np.savez(out / "head.npz", **sd)
    res = {f"in_{k}": v for k, v in inputs.items()}
    for name, dtype in (("f32", torch.float32), ("f64", torch.float64)):
        res.update({f"{name}_{k}": v for k, v in official_forward(model, inputs, dtype).items()})
    res.update({f"head_{k}": v for k, v in heads.items()})
    res["versions"] = np.asarray(", ".join(f"{p} {importlib.metadata.version(p)}" for p in OFFICIAL_PACKAGES))
    np.savez(out / "official.npz", **res)
    print(f"official: wrote {out}/official.npz, asset.npz, head.npz, glb/")


# ---- the project's half ---------------------------------------------------------------------------


def _rel(a, ref) -> float:
    """max |a − ref| / max |ref| over the whole array."""
    a, ref = np.asarray(a, np.float64), np.asarray(ref, np.float64)
    return float(np.max(np.abs(a - ref)) / np.max(np.abs(ref)))


def _abs(a, ref) -> float:
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(ref, np.float64))))


def compare_mhr(work: Path, ref: dict) -> list[tuple]:
    """Rows ``(quantity, float32, float64, unit)`` of the MHR forward."""
    import jax
    import jax.numpy as jnp

    from distill import mhr

    rows = {}
    for name, dtype in (("f32", jnp.float32), ("f64", jnp.float64)):
        asset = mhr.load_asset(work / "asset.npz", dtype=dtype)

        def one(b, t, e, asset=asset):
            o = mhr.forward(asset, b, t, e)
            corr = mhr.pose_correctives(asset, o.joint_params)
            return o.vertices, o.joints, o.joint_rotations, o.joint_scales, corr

        args = [jnp.asarray(ref[f"in_{k}"], dtype) for k in ("identity", "theta", "expression")]
        v, j, R, s, c = jax.jit(jax.vmap(one))(*args)
        rows[name] = {
            "vertices": _rel(v, ref[f"{name}_vertices"]),
            "joints": _rel(j, ref[f"{name}_joints"]),
            "joint rotations": _abs(R, ref[f"{name}_rotations"]),
            "joint scales": _rel(s, ref[f"{name}_scales"]),
            "corrective offsets": _rel(c, ref[f"{name}_correctives"]),
        }
    units = {"joint rotations": "max abs, entries of R"}
    return [(k, rows["f32"][k], rows["f64"][k], units.get(k, "relative")) for k in rows["f32"]]


def compare_head(work: Path, ref: dict) -> list[tuple]:
    """Rows ``(quantity, value, unit)`` of the head, raw outputs to 2D pixels (float32)."""
    import jax
    import jax.numpy as jnp

    from distill import mhr
    from distill.crop import CropCamera, crop_intrinsics
    from distill.sam3dbody import make_body
    from distill.sam3dbody_head import image_centre_in_crop, load_checkpoint

    head, buffers = load_checkpoint(work / "head.npz")
    body = make_body(mhr.load_asset(work / "head_asset.npz"), buffers)
    g = {k[5:]: v for k, v in ref.items() if k.startswith("head_")}
    tok = jnp.asarray(g["tokens"])
    raw = np.asarray(jax.vmap(head)(tok))
    rows = [
        ("raw pose outputs (token → init_pose + proj)", _rel(raw[:, :519], g["raw_pose"]), "relative"),
        ("raw camera outputs (s, tx, ty)", _rel(raw[:, 519:], g["raw_cam"]), "relative"),
    ]
    params = jnp.asarray(np.concatenate([g["raw_used"], g["raw_cam"]], 1), jnp.float32)
    theta = np.asarray(jax.vmap(body.model_params)(params)[1])
    locked = slice(N_TOKENS - N_LOCKED, N_TOKENS)
    rows.append(("204 MHR model parameters", _abs(theta, g["model_params"]), "max abs (rad, cm, log2 scale)"))
    rows.append(
        (
            f"  of which the {N_LOCKED} poses at gimbal lock",
            _abs(theta[locked], g["model_params"][locked]),
            "max abs",
        )
    )
    crops = [
        CropCamera(tuple(b), CROP_HW, crop_intrinsics(g["K"], tuple(b), CROP_HW), g["K"]) for b in g["box"]
    ]
    Kc = jnp.asarray(np.stack([c.K for c in crops]), jnp.float32)
    centre = jnp.asarray(np.stack([image_centre_in_crop(c, g["image_wh"]) for c in crops]), jnp.float32)
    D = np.diag([1.0, -1.0, -1.0])
    t_mm = {}
    for mode in ("image", "intrinsics"):
        h = dataclasses.replace(head, centre=mode)
        p = jax.vmap(lambda q, K, c: h.resolve_camera(q, K, CROP_HW, image_centre=c))(params, Kc, centre)
        out = jax.vmap(body.forward)(p)
        c = np.asarray(p[:, 519:], np.float64)
        t = np.stack([c[:, 0] * np.exp(c[:, 2]), c[:, 1] * np.exp(c[:, 2]), np.exp(c[:, 2])], 1)
        t_mm[mode] = t
        kp = np.asarray(out.keypoints[:, :70], np.float64)
        uv = np.einsum("ab,nkb->nka", g["K"], kp / kp[..., 2:])[..., :2]
        rows += [
            (f"[{mode}] camera translation", _rel(t / 1000.0, g[f"cam_t_{mode}"]), "relative"),
            (f"[{mode}] 2D keypoints (70)", _abs(uv, g[f"keypoints_2d_{mode}"]), "px"),
        ]
        if mode == "intrinsics":
            rel = lambda a, b: _rel((np.asarray(a) - t[:, None]) / 1000.0, b)  # noqa: E731
            rows += [
                ("vertices (camera translation removed)", rel(out.vertices, g["vertices"]), "relative"),
                ("keypoints 3D (70)", rel(out.keypoints[:, :70], g["keypoints_3d"]), "relative"),
                ("joints (127)", rel(out.joints, g["joints"]), "relative"),
                (
                    "joint rotations vs diag(1,−1,−1)·R_official",
                    _abs(out.joint_rotations, D @ g["rotations"]),
                    "max abs, entries of R",
                ),
                (
                    "joint rotations vs R_official (unflipped)",
                    _abs(out.joint_rotations, g["rotations"]),
                    "max abs, entries of R",
                ),
            ]
    gap = np.linalg.norm(t_mm["image"] - t_mm["intrinsics"], axis=1)
    share = 100 * float(np.max(gap / np.linalg.norm(t_mm["intrinsics"], axis=1)))
    rows.append(
        (
            "camera translation, image against intrinsics centre (the setting's effect)",
            float(gap.max()),
            f"mm ({share:.1f} % of the distance)",
        )
    )
    return rows


def compare(work: Path) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # the float32 rows keep float32 inputs and assets
    with np.load(work / "official.npz", allow_pickle=False) as z:
        ref = {k: np.asarray(z[k]) for k in z.files}
    print(f"official code: {ref['versions']}; the project's: jax {jax.__version__}")
    print(
        f"\nMHR forward, {N_SETS} parameter sets, random {J}-joint official asset ({V} vertices, a chain "
        f"{CHAIN} deep, joint scales up to 2^{np.log2(np.max(ref['f64_scales'])):.1f}, |vertex| up to "
        f"{np.max(np.abs(ref['f64_vertices'])):.3g} cm)\n"
    )
    print("| quantity | float32 | float64 | measure |\n| --- | --- | --- | --- |")
    mhr_rows = compare_mhr(work, ref)
    for q, a, b, unit in mhr_rows:
        print(f"| {q} | {a:.2e} | {b:.2e} | {unit} |")
    print(
        f"\nSAM 3D Body head end to end, {N_TOKENS} tokens, {N_LOCKED} of them at gimbal lock, {HEAD_CHAIN}-deep "
        f"body, principal point {K_FULL[0, 2] - IMAGE_WH[0] / 2:+.1f}, {K_FULL[1, 2] - IMAGE_WH[1] / 2:+.1f} px "
        f"off the image centre (float32)\n"
    )
    print("| quantity | value | measure |\n| --- | --- | --- |")
    head_rows = compare_head(work, ref)
    for q, a, unit in head_rows:
        print(f"| {q} | {a:.3g} | {unit} |")
    worst_mhr = max(a for q, a, _, _ in mhr_rows if q in ("vertices", "joints"))
    worst_px = max(a for q, a, u in head_rows if u == "px")
    ok = worst_mhr <= MHR_REL_TOL and worst_px <= HEAD_PX_TOL
    print(
        f"\nMHR float32 {worst_mhr:.2e} relative (limit {MHR_REL_TOL:g}), head 2D {worst_px:.2e} px "
        f"(limit {HEAD_PX_TOL:g}): {'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("half", choices=("official", "compare"))
    ap.add_argument("dir", type=Path)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.half == "official":
        official(a.dir, a.seed)
        return 0
    return compare(a.dir)


if __name__ == "__main__":
    sys.exit(main())
