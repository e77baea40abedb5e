"""Render + all losses, forward + backward, at MHR-LOD1 size and a 256 × 192 crop.

Measures, for the jit-compiled gradient of the total loss with respect to the body parameters
(what one training step differentiates): wall time per sample (CPU unless another backend is the
default) and the compiled step's memory analysis at several batch sizes, from which the per-sample
memory (slope) and the largest batch a 40 GB accelerator holds are derived.

``--rig mhr`` is the MHR body (:class:`distill.sam3dbody.MHRBody`) on a synthetic asset of LOD1 sizes with
the pose correctives on (:func:`distill.mhr.make_lod1_sized_asset`), driven by SAM 3D Body's 522-vector.

Usage: ``python benchmarks/render.py [--patch 8] [--batches 1 2 4] [--reps 3] [--rig lod1|infant|mhr]``
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from distill.body import forward, make_lod1_sized_rig
from distill.losses import LossConfig, TeacherLabels, compute_losses
from distill.params import rest_params
from distill.render import rasterize
from distill.rig_infant import infant_rig

SIZE = (256, 192)


@functools.lru_cache(maxsize=1)
def mhr_body():
    from distill import mhr, sam3dbody

    return sam3dbody.make_body(mhr.make_asset(mhr.make_lod1_sized_asset()), sam3dbody.synthetic_buffers())


def setup(rig_name: str, batch: int, cfg: LossConfig, seed: int = 0):
    if rig_name == "mhr":
        from distill.sam3dbody import zero_pose_init

        rig = mhr_body()
    else:
        rig = make_lod1_sized_rig() if rig_name == "lod1" else infant_rig()
    tz = 2500.0 if rig_name in ("lod1", "mhr") else 1100.0
    f = SIZE[0] * tz / 900.0
    K = jnp.array([[f, 0, (SIZE[1] - 1) / 2], [0, f, (SIZE[0] - 1) / 2], [0, 0, 1.0]], jnp.float32)
    if rig_name == "mhr":
        p0 = jnp.asarray(np.concatenate([zero_pose_init(), [0.0, 0.0, np.log(tz)]]), jnp.float32)
    else:
        p0 = jnp.asarray(rest_params(rig, tz), jnp.float32)
    key = jax.random.PRNGKey(seed)
    params = p0 + 0.02 * jax.random.normal(key, (batch, p0.shape[0]))
    out = forward(rig, p0)
    r = rasterize(out.vertices, rig.faces, K, SIZE, patch=cfg.render_patch)
    kp = jnp.concatenate([out.keypoints[:, :2] / out.keypoints[:, 2:] * f + K[:2, 2], jnp.ones((308, 1))], -1)
    lab = TeacherLabels(
        kp, 0.5 * r.depth + 3.0, r.normals, r.mask.astype(jnp.int32), r.mask, jnp.asarray(1.0)
    )
    labels = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), lab)
    return rig, K, params, labels


def make_step(cfg: LossConfig):
    def loss(params, rig, K, labels):
        terms = jax.vmap(compute_losses, in_axes=(None, 0, None, 0, None))(rig, params, K, labels, cfg)
        return jnp.mean(terms["total"])

    return jax.jit(jax.value_and_grad(loss))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default="lod1", choices=["lod1", "infant", "mhr"])
    ap.add_argument("--patch", type=int, default=8)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--gpu-gb", type=float, default=40.0)
    a = ap.parse_args(argv)
    cfg = LossConfig(render_patch=a.patch)
    step = make_step(cfg)
    rows = []
    for b in a.batches:
        rig, K, params, labels = setup(a.rig, b, cfg)
        if b == a.batches[0]:
            leaves = jax.tree_util.tree_leaves(rig)
            print(
                json.dumps(
                    {
                        "rig": a.rig,
                        "vertices": int(rig.faces.max()) + 1,
                        "faces": int(rig.faces.shape[0]),
                        "body_mb": sum(x.size * x.dtype.itemsize for x in leaves) / 2**20,
                    }
                )
            )
        compiled = step.lower(params, rig, K, labels).compile()
        mem = compiled.memory_analysis()
        t0 = time.perf_counter()
        val, g = compiled(params, rig, K, labels)
        jax.block_until_ready(g)
        first = time.perf_counter() - t0
        times = []
        for _ in range(a.reps):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(params, rig, K, labels))
            times.append(time.perf_counter() - t0)
        assert bool(jnp.all(jnp.isfinite(g))), "non-finite gradient"
        rows.append(
            {
                "batch": b,
                "step_s": float(np.median(times)),
                "first_call_s": first,
                "per_sample_s": float(np.median(times)) / b,
                "temp_mb": mem.temp_size_in_bytes / 2**20,
                "argument_mb": mem.argument_size_in_bytes / 2**20,
                "output_mb": mem.output_size_in_bytes / 2**20,
                "loss": float(val),
            }
        )
        print(json.dumps(rows[-1]))
    if len(rows) >= 2:
        b0, b1 = rows[0], rows[-1]
        tot = lambda r: r["temp_mb"] + r["argument_mb"] + r["output_mb"]  # noqa: E731
        per = (tot(b1) - tot(b0)) / (b1["batch"] - b0["batch"])
        fixed = tot(b0) - per * b0["batch"]
        fits = int((a.gpu_gb * 1024 - fixed) // max(per, 1e-9))
        print(
            json.dumps(
                {
                    "backend": jax.default_backend(),
                    "rig": a.rig,
                    "patch": a.patch,
                    "per_sample_mb": per,
                    "fixed_mb": fixed,
                    "batch32_mb": fixed + 32 * per,
                    f"max_batch_{a.gpu_gb:g}gb": fits,
                    "fits_batch32": fits >= 32,
                }
            )
        )


if __name__ == "__main__":
    main()
