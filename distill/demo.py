"""The trainer settings of ``mvbench demo`` (and of the tests' small training runs).

The demo trains on CPU in a few minutes, so it departs from the paper's run in size, not in
method: the published objective (every :class:`~distill.config_sections.LossConfig` default:
weights 0.5/0.5/0.5/0.1, keypoint groups 1.0/1.0/0.5/0.1, Huber at 4 image px), 48×36 crops, a
coarse mesh, 300 updates at a larger learning rate than the paper's 2e-5 (which is meant for
~20k updates).
"""

from __future__ import annotations

import os
from typing import Any

from distill.config import Config

#: what the demo changes from :class:`distill.config.Config`'s defaults, per section
DEMO_SETTINGS: dict[str, dict[str, Any]] = {
    "data": {"crop_hw": [48, 36], "mesh_spacing_mm": 30.0},
    "loader": {"recording_cap": 40, "interleave": 4},
    "loss": {"render_patch": 8},  # the rasterizer's patch shrinks with the crop; the objective is the paper's
    "optim": {"lr": 1e-4, "warmup_steps": 10, "steps": 300, "batch_size": 4},
    "features": {"token_dim": 256, "hidden": 512},
    "train": {"val_every": 50, "val_batches": 2, "log_every": 10, "ckpt_every": 100, "progress": True},
}


def demo_config(cohort: str | os.PathLike, **sections: dict[str, Any]) -> Config:
    """The small CPU demo run (≈ 2–3 min on 2 cores) on ``cohort``: :data:`DEMO_SETTINGS` over the
    defaults, then ``sections``' overrides, e.g. ``optim={"steps": 50}``.

    Raises:
        InputError: an override names an unknown key or a bad value.
    """
    settings = {sec: dict(vals) for sec, vals in DEMO_SETTINGS.items()}
    settings["data"]["cohort"] = str(cohort)
    for sec, vals in sections.items():
        settings.setdefault(sec, {}).update(vals)
    return Config().replace(**settings)
