"""Training-step throughput on CPU: steps/s and samples/s at the demo size and at MHR-LOD1 size,
and how the effective batch (batch × accumulation, split over devices) scales.

    python benchmarks/train.py [--quick] [--devices N] [--mhr]

The step measured is the real jit-compiled train step (:func:`distill.step.make_train_step`:
pose head → forward kinematics + skinning → rasterizer + soft silhouette → all losses → backward →
masked Adam update). Batches are built once from a render of the rig itself (labels = a rest-pose
render with noisy keypoints), so the timing is the step alone, not the loader. ``--devices N``
re-runs itself with ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (host "devices" share
the same cores: this shows the sharding works and what it costs, not a speed-up). ``--mhr`` adds the
real student's configuration: SAM 3D Body's head shapes (1024 → 128 → 519 + camera) driving the MHR
body on a synthetic LOD1-sized asset with the pose correctives on (:mod:`distill.sam3dbody`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def _batch(rig, crop_hw, n, token_dim, seed=0):
    import jax.numpy as jnp

    from distill.body import forward
    from distill.params import rest_params
    from distill.render import rasterize

    H, W = crop_hw
    f = 1.2 * max(H, W)
    K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]], np.float32)
    if hasattr(rig, "asset"):  # the MHR body: zero pose at 4 m
        from distill.sam3dbody import zero_pose_init

        p = np.concatenate([zero_pose_init(), [0.0, 0.0, np.log(4000.0)]]).astype(np.float32)
    else:
        p = rest_params(rig, tz_mm=1500.0 if rig.n_vertices < 15000 else 4000.0).astype(np.float32)
    out = forward(rig, jnp.asarray(p))
    r = rasterize(out.vertices, rig.faces, jnp.asarray(K), (H, W), patch=8)
    uv = np.asarray(out.keypoints[:, :2] / out.keypoints[:, 2:3]) @ K[:2, :2].T + K[:2, 2]
    rng = np.random.default_rng(seed)
    kp = np.concatenate([uv + rng.normal(0, 1, uv.shape), np.full((uv.shape[0], 1), 0.9)], 1).astype(
        np.float32
    )
    one = dict(
        tokens=rng.normal(size=token_dim).astype(np.float32),
        K=K,
        K_full=K,
        dist=np.zeros(5, np.float32),
        image_centre=K[:2, 2].copy(),
        keypoints=kp,
        depth=np.where(np.asarray(r.mask), np.asarray(r.depth), np.nan).astype(np.float32),
        normals=np.asarray(r.normals, np.float32),
        segmentation=np.where(np.asarray(r.mask), 22, 0).astype(np.int32),
        mask=np.asarray(r.mask),
        det_score=np.float32(0.9),
    )
    return {k: np.stack([v] * n) for k, v in one.items()}


def bench(rig_name: str, crop_hw, batch: int, accumulation: int, repeats: int, patch: int) -> dict:
    import jax

    from distill.config import Config
    from distill.head import PoseHead
    from distill.params import rest_params
    from distill.step import Placement, make_optimizer, make_train_step

    if rig_name == "demo":
        from distill.components import student_rig

        rig = student_rig(30.0)  # distill.demo.demo_config's mesh
    elif rig_name == "mhr":
        from distill import mhr, sam3dbody

        rig = sam3dbody.make_body(mhr.make_asset(mhr.make_lod1_sized_asset()), sam3dbody.synthetic_buffers())
    else:
        from distill.body import make_lod1_sized_rig

        rig = make_lod1_sized_rig()
    token_dim = 256 if rig_name == "demo" else 1024
    hidden = 512 if rig_name == "demo" else 1024
    cfg = Config().replace(
        optim={"batch_size": batch, "accumulation": accumulation, "lr": 1e-4, "warmup_steps": 0},
        loss={"render_patch": patch},
    )
    if rig_name == "mhr":
        from distill.sam3dbody_head import synthetic_head

        head = synthetic_head(token_dim, f_over_w=1.2 * max(crop_hw) / crop_hw[1], tz_m=4.0)
    else:
        head = PoseHead(
            token_dim,
            rig.layout,
            hidden=hidden,
            init_params=rest_params(rig, 1500.0),
            key=jax.random.PRNGKey(0),
        )
    opt = make_optimizer(cfg, head)
    step = make_train_step(cfg.loss, opt)
    place = Placement()
    arrays = _batch(rig, crop_hw, batch * accumulation, token_dim)
    arrays = {k: v.reshape((accumulation, batch) + v.shape[1:]) for k, v in arrays.items()}
    b = place.batch(arrays)
    h, s, r = place.replicate(head), place.replicate(opt.init(head)), place.replicate(rig)
    t0 = time.perf_counter()
    h, s, terms = step(h, s, r, b)
    jax.block_until_ready(terms)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        h, s, terms = step(h, s, r, b)
    jax.block_until_ready(terms)
    dt = (time.perf_counter() - t0) / repeats
    return dict(
        rig=rig_name,
        vertices=int(rig.n_vertices),
        faces=int(rig.faces.shape[0]),
        crop=f"{crop_hw[0]}x{crop_hw[1]}",
        devices=place.n,
        batch=batch,
        accumulation=accumulation,
        effective_batch=batch * accumulation,
        compile_s=round(compile_s, 1),
        step_s=round(dt, 3),
        steps_per_s=round(1 / dt, 3),
        samples_per_s=round(batch * accumulation / dt, 2),
        total=float(terms["total"]),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer configurations and repeats")
    ap.add_argument("--devices", type=int, default=1, help="forced host devices (re-runs itself)")
    ap.add_argument("--json", action="store_true", help="print JSON lines only")
    ap.add_argument("--mhr", action="store_true", help="add the MHR body + SAM 3D Body head at LOD1 size")
    ap.add_argument("--only-lod1", action="store_true", help="skip the demo-size configurations")
    args = ap.parse_args()
    if args.devices > 1 and "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        env = dict(
            os.environ,
            XLA_FLAGS=f"--xla_force_host_platform_device_count={args.devices}",
            JAX_PLATFORMS="cpu",
        )
        sys.exit(subprocess.call([sys.executable, __file__] + sys.argv[1:], env=env))
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    rep = 2 if args.quick else 5
    configs = [("demo", (48, 36), 4, 1, 8), ("demo", (48, 36), 2, 2, 8)]
    if not args.quick:
        configs += [("demo", (48, 36), 8, 1, 8), ("demo", (48, 36), 4, 2, 8), ("demo", (64, 48), 4, 1, 8)]
    if args.only_lod1:
        configs = []
    configs += [("lod1", (256, 192), 2, 1, 8)]
    if args.mhr:
        configs += [("mhr", (256, 192), 2, 1, 8)]
    rows = []
    for name, crop, b, a, patch in configs:
        b = max(b, args.devices) // args.devices * args.devices
        row = bench(name, crop, b, a, 1 if name in ("lod1", "mhr") else rep, patch)
        rows.append(row)
        print(
            json.dumps(row)
            if args.json
            else f"{row['rig']:5s} V={row['vertices']:6d} crop {row['crop']:8s} dev {row['devices']} B={row['batch']} "
            f"A={row['accumulation']} eff={row['effective_batch']:2d}  {row['step_s']:.3f} s/step  "
            f"{row['steps_per_s']:.2f} steps/s  {row['samples_per_s']:.1f} samples/s  (compile {row['compile_s']} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
