"""SAM 3D Body's pose and camera heads (Equinox) and their checkpoints.

Read from SAM 3D Body's public code (``sam_3d_body/models/heads/mhr_head.py``, ``camera_head.py``,
``meta_arch/sam3d_body.py``); an independent implementation. The output layout and the MHR body
the heads drive: :mod:`distill.sam3dbody`.

**Camera** (``PerspectiveHead.perspective_projection``, ``is_atlas``): ``s ← −s``, ``ty ← −ty``;
``b = bbox_size · s``; ``tz = 2f / b``; ``t = (tx + 2(c_x − p_x)/b, ty + 2(c_y − p_y)/b, tz)`` m, with
``f`` the focal length, ``c`` the box centre and ``p`` the **camera centre**, a setting
(:data:`CENTRES`, :attr:`SAM3DHead.centre`; SAM 3D Body's ``MODEL.DECODER.USE_INTRIN_CENTER``):

* ``"intrinsics"`` — ``p`` = the intrinsics' principal point (``USE_INTRIN_CENTER: true``, what the
  released ``sam-3d-body-dinov3`` config sets; :data:`DEFAULT_CENTRE`);
* ``"image"`` — ``p`` = the image centre ``(W/2, H/2)`` in the coordinates the box and intrinsics are
  given in (``USE_INTRIN_CENTER: false``, SAM 3D Body's code default). Its projection to 2D still
  uses the intrinsics, so where the principal point is off-centre the two settings put the body
  apart by about ``(image centre − principal point)`` px.

:func:`load_checkpoint` takes the setting from the ``model_config.yaml`` beside the checkpoint (or
one folder up, where SAM 3D Body's loader looks) when there is one, else :data:`DEFAULT_CENTRE`.
Here every term is taken from the crop camera (``f_crop / W_crop = f / bbox_size``), so the crop
intrinsics suffice for ``"intrinsics"``; ``"image"`` also needs the image centre in crop pixels
(:func:`image_centre_in_crop`): :meth:`SAM3DHead.resolve_camera`.

**Checkpoint → Equinox** (:func:`load_checkpoint`; a SAM 3D Body ``state_dict`` in safetensors, npz,
or a torch file with the ``torch`` extra; a top-level ``state_dict``/``model`` wrapper and a
``module.``/``model.`` prefix are removed):

| state-dict key | Equinox |
| --- | --- |
| ``head_pose.proj.layers.{i}.0.weight`` / ``.bias`` (i < depth − 1) | ``SAM3DHead.pose[i]`` (ReLU after) |
| ``head_pose.proj.layers.{depth−1}.weight`` / ``.bias`` | ``SAM3DHead.pose[-1]`` (519 outputs) |
| ``init_pose.weight`` ``[1, 519]`` | ``SAM3DHead.init_pose`` |
| ``head_camera.proj.layers…`` (same pattern, 3 outputs) | ``SAM3DHead.camera`` |
| ``init_camera.weight`` ``[1, 3]`` | ``SAM3DHead.init_camera`` |
| ``head_pose.scale_mean`` [68], ``scale_comps`` [28, 68] | :class:`Sam3dBuffers` |
| ``head_pose.hand_pose_mean`` [54], ``hand_pose_comps`` [54, 54] | :class:`Sam3dBuffers` |
| ``head_pose.hand_joint_idxs_left`` / ``_right`` [27] | :class:`Sam3dBuffers` |
| ``head_pose.keypoint_mapping`` [308, V + J] | keypoint map (sparse; used when the asset has none) |

Equinox's ``Linear.weight`` is ``[out, in]`` like torch's, so weights are copied as they are.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, PyTree

from distill.params import ParamLayout
from distill.sam3dbody import LAYOUT, N_POSE, Sam3dBuffers, zero_pose_init
from mvbench.errors import InputError

if TYPE_CHECKING:
    from distill.crop import CropCamera

#: the camera head's centre settings (module docstring)
CENTRES = ("image", "intrinsics")
#: what the released SAM 3D Body config uses (``MODEL.DECODER.USE_INTRIN_CENTER: true``)
DEFAULT_CENTRE = "intrinsics"


def _ffn(layers, x):
    for lin in layers[:-1]:
        x = jax.nn.relu(lin(x))
    return layers[-1](x)


class SAM3DHead(eqx.Module):
    """``MHRHead.proj`` + ``init_pose`` and ``PerspectiveHead.proj`` + ``init_camera``.

    ``head(token [D]) → [522]`` = ``(init_pose + pose(token), init_camera + camera(token))``; the
    last 3 entries are SAM 3D Body's raw camera ``(s, tx, ty)`` until :meth:`resolve_camera`
    turns them into the body's ``(x/z, y/z, log z)``, about the camera centre ``centre``
    (:data:`CENTRES`).
    """

    pose: list
    camera: list
    init_pose: jax.Array
    init_camera: jax.Array
    layout: ParamLayout = eqx.field(static=True, default=LAYOUT)
    centre: str = eqx.field(static=True, default=DEFAULT_CENTRE)

    def __check_init__(self):
        if self.centre not in CENTRES:
            raise ValueError(f"camera centre must be one of {CENTRES}, got {self.centre!r}")

    def __call__(self, token: Float[Array, " D"]) -> Float[Array, " 522"]:
        return jnp.concatenate(
            [self.init_pose + _ffn(self.pose, token), self.init_camera + _ffn(self.camera, token)]
        )

    @property
    def token_dim(self) -> int:
        return int(self.pose[0].weight.shape[1])

    @property
    def hidden(self) -> int:
        return int(self.pose[0].weight.shape[0])

    def resolve_camera(
        self,
        params: Float[Array, " 522"],
        K: Float[Array, "3 3"],
        crop_hw: tuple[int, int],
        image_centre: Float[Array, " 2"] | None = None,
    ) -> Float[Array, " 522"]:
        """Raw ``(s, tx, ty)`` → ``(x/z, y/z, log z)`` (mm) for the crop with intrinsics ``K`` and size
        ``crop_hw``; ``tz`` is clamped to ≥ 1 mm before the log (a body at or behind the camera).

        The camera centre is ``K``'s principal point (``centre = "intrinsics"``) or ``image_centre``,
        the full image's centre in crop px (``"image"``; :func:`image_centre_in_crop`), which that
        setting requires.
        """
        H, W = crop_hw
        if self.centre == "image":
            if image_centre is None:
                raise InputError(
                    None,
                    "SAM 3D Body's camera centre 'image' (model_config.yaml: USE_INTRIN_CENTER "
                    "false) needs the image centre of each crop; this caller passes the crop "
                    "intrinsics only (centre 'intrinsics' needs nothing more)",
                )
            px, py = image_centre[0], image_centre[1]
        else:
            px, py = K[0, 2], K[1, 2]
        s, tx, ty = -params[N_POSE], params[N_POSE + 1], -params[N_POSE + 2]
        b = W * s + 1e-8
        tz = 2.0 * K[0, 0] / b
        x = tx + 2.0 * ((W - 1) / 2.0 - px) / b
        y = ty + 2.0 * ((H - 1) / 2.0 - py) / b
        tzc = jnp.maximum(tz, 1e-3)
        return params.at[N_POSE:].set(jnp.stack([x / tzc, y / tzc, jnp.log(1000.0 * tzc)]))

    def trainable_mask(self, train_shape_scale: bool) -> PyTree[Bool[Array, "..."]]:
        """Pytree of bools like the head (True = may change): shape/scale rows frozen unless asked."""
        from distill.head import output_row_mask

        rows = jnp.asarray(output_row_mask(self.layout, train_shape_scale)[:N_POSE])
        full = jax.tree_util.tree_map(lambda a: jnp.ones(a.shape, bool), eqx.filter(self, eqx.is_array))
        last = self.pose[-1]
        return eqx.tree_at(
            lambda h: (h.pose[-1].weight, h.pose[-1].bias, h.init_pose),
            full,
            (jnp.broadcast_to(rows[:, None], last.weight.shape), rows, rows),
        )


def image_centre_in_crop(crop: CropCamera, image_wh: tuple[int, int]) -> Float[np.ndarray, " 2"]:
    """``[2]`` crop px of the full image's centre ``(W/2, H/2)`` as SAM 3D Body computes it (the
    ``image`` centre: half the size, in the coordinates the box and intrinsics are given in)."""
    W, H = (float(v) for v in image_wh)
    return np.asarray(crop.to_crop(np.array([0.5 * W, 0.5 * H])), np.float64)


def centre_from_config(checkpoint: str | os.PathLike) -> str | None:
    """The camera centre a SAM 3D Body checkpoint's ``model_config.yaml`` (beside it or one folder
    up) sets — ``MODEL.DECODER.USE_INTRIN_CENTER``, False when absent as in SAM 3D Body's code — or
    None when there is no such file."""
    p = Path(checkpoint)
    for cand in (p.parent / "model_config.yaml", p.parent.parent / "model_config.yaml"):
        if cand.is_file():
            import yaml

            try:
                cfg = yaml.safe_load(cand.read_text()) or {}
                flag = ((cfg.get("MODEL") or {}).get("DECODER") or {}).get("USE_INTRIN_CENTER", False)
            except (yaml.YAMLError, AttributeError) as exc:
                raise InputError(
                    cand, f"unreadable SAM 3D Body config ({type(exc).__name__}: {exc})"
                ) from None
            if not isinstance(flag, bool):
                raise InputError(cand, f"MODEL.DECODER.USE_INTRIN_CENTER must be true or false, got {flag!r}")
            return "intrinsics" if flag else "image"
    return None


def _linear(w, b):
    lin = eqx.nn.Linear(w.shape[1], w.shape[0], key=jax.random.PRNGKey(0))
    return eqx.tree_at(
        lambda m: (m.weight, m.bias), lin, (jnp.asarray(w, jnp.float32), jnp.asarray(b, jnp.float32))
    )


def _ffn_from(sd: dict, prefix: str, path) -> list:
    layers, i = [], 0
    while f"{prefix}.layers.{i}.0.weight" in sd:
        layers.append(_linear(sd[f"{prefix}.layers.{i}.0.weight"], sd[f"{prefix}.layers.{i}.0.bias"]))
        i += 1
    if f"{prefix}.layers.{i}.weight" not in sd:
        raise InputError(path, f"SAM 3D Body checkpoint lacks {prefix}.layers.{i}.weight")
    layers.append(_linear(sd[f"{prefix}.layers.{i}.weight"], sd[f"{prefix}.layers.{i}.bias"]))
    for a, b in zip(layers[:-1], layers[1:]):
        if a.weight.shape[0] != b.weight.shape[1]:
            raise InputError(
                path, f"{prefix}: layer widths do not chain ({a.weight.shape} → {b.weight.shape})"
            )
    return layers


def read_state_dict(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """A checkpoint's state dict as numpy arrays (safetensors, npz, or torch with the extra)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "SAM 3D Body checkpoint not found")
    try:
        if p.suffix == ".safetensors":
            from safetensors.numpy import load_file

            sd = dict(load_file(str(p)))
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                sd = {k: np.asarray(z[k]) for k in z.files}
        else:
            try:
                import torch
            except ImportError:
                raise InputError(
                    p,
                    "a torch checkpoint needs the 'torch' extra (pip install mvbench[torch]); "
                    "or convert it to .safetensors",
                ) from None
            obj = torch.load(str(p), map_location="cpu", weights_only=True)
            for key in ("state_dict", "model"):
                if isinstance(obj, dict) and key in obj and isinstance(obj[key], dict):
                    obj = obj[key]
            sd = {k: v.detach().cpu().numpy() for k, v in obj.items() if hasattr(v, "detach")}
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        raise InputError(p, f"unreadable SAM 3D Body checkpoint ({type(exc).__name__}: {exc})") from None
    for pre in ("module.", "model."):
        if sd and all(k.startswith(pre) for k in sd):
            sd = {k[len(pre) :]: v for k, v in sd.items()}
    return sd


def load_checkpoint(path: str | os.PathLike, centre: str | None = None) -> tuple[SAM3DHead, Sam3dBuffers]:
    """The pose + camera heads and the MHR-head buffers of a SAM 3D Body checkpoint (the module
    docstring's table). ``centre``: the camera centre (:data:`CENTRES`); None = the one the
    checkpoint's ``model_config.yaml`` sets (:func:`centre_from_config`), else :data:`DEFAULT_CENTRE`."""
    if centre is not None and centre not in CENTRES:
        raise InputError(path, f"camera centre must be one of {CENTRES}, got {centre!r}")
    sd = read_state_dict(path)
    centre = centre or centre_from_config(path) or DEFAULT_CENTRE
    for k in (
        "init_pose.weight",
        "init_camera.weight",
        "head_pose.scale_mean",
        "head_pose.scale_comps",
        "head_pose.hand_pose_mean",
        "head_pose.hand_pose_comps",
        "head_pose.hand_joint_idxs_left",
        "head_pose.hand_joint_idxs_right",
    ):
        if k not in sd:
            raise InputError(path, f"not a SAM 3D Body checkpoint: no {k!r}")
    pose, cam = _ffn_from(sd, "head_pose.proj", path), _ffn_from(sd, "head_camera.proj", path)
    ip, ic = np.asarray(sd["init_pose.weight"]).reshape(-1), np.asarray(sd["init_camera.weight"]).reshape(-1)
    if pose[-1].weight.shape[0] != N_POSE or ip.shape != (N_POSE,):
        raise InputError(
            path,
            f"pose head gives {pose[-1].weight.shape[0]} outputs / init_pose {ip.shape}; expected {N_POSE}",
        )
    if cam[-1].weight.shape[0] != 3 or ic.shape != (3,):
        raise InputError(path, "camera head must give 3 outputs (s, tx, ty)")
    if pose[0].weight.shape[1] != cam[0].weight.shape[1]:
        raise InputError(path, "pose and camera heads take tokens of different widths")
    head = SAM3DHead(pose, cam, jnp.asarray(ip, jnp.float32), jnp.asarray(ic, jnp.float32), centre=centre)
    g = lambda k: np.asarray(sd[f"head_pose.{k}"])  # noqa: E731
    km = g("keypoint_mapping").astype(np.float32) if "head_pose.keypoint_mapping" in sd else None
    buf = Sam3dBuffers(
        g("scale_mean"),
        g("scale_comps"),
        g("hand_pose_mean"),
        g("hand_pose_comps"),
        g("hand_joint_idxs_left").astype(np.int64),
        g("hand_joint_idxs_right").astype(np.int64),
        km,
    )
    if buf.scale_comps.shape != (28, buf.scale_mean.shape[0]) or buf.hand_pose_comps.shape != (54, 54):
        raise InputError(path, "scale_comps / hand_pose_comps have unexpected shapes")
    return head, buf


def head_state_dict(head: SAM3DHead, buffers: Sam3dBuffers | None = None) -> dict[str, np.ndarray]:
    """The inverse of :func:`load_checkpoint` (numpy state dict with SAM 3D Body's key names)."""
    sd = {}
    for prefix, layers in (("head_pose.proj", head.pose), ("head_camera.proj", head.camera)):
        for i, lin in enumerate(layers):
            key = f"{prefix}.layers.{i}" + ("" if i == len(layers) - 1 else ".0")
            sd[f"{key}.weight"], sd[f"{key}.bias"] = np.asarray(lin.weight), np.asarray(lin.bias)
    sd["init_pose.weight"], sd["init_camera.weight"] = (
        np.asarray(head.init_pose)[None],
        np.asarray(head.init_camera)[None],
    )
    if buffers is not None:
        for f in dataclasses.fields(buffers):
            v = getattr(buffers, f.name)
            if v is not None:
                sd[f"head_pose.{f.name}"] = np.asarray(v)
    return sd


def synthetic_head(
    token_dim: int = 1024,
    seed: int = 0,
    f_over_w: float = 1.5,
    tz_m: float = 2.5,
    centre: str = DEFAULT_CENTRE,
) -> SAM3DHead:
    """A randomly initialised SAM 3D Body head of the real shapes (``hidden = token_dim // 8``), its
    initial estimate the zero pose at ``tz_m`` for a crop with ``f / W = f_over_w`` (benchmarks)."""
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    h = token_dim // 8

    def lin(key, i, o, scale):
        m = eqx.nn.Linear(i, o, key=key)
        return eqx.tree_at(lambda l: (l.weight, l.bias), m, (m.weight * scale, jnp.zeros(o)))

    cam0 = jnp.asarray([-2.0 * f_over_w / tz_m, 0.0, 0.0])  # s' = −s = 2 f / (W tz)
    return SAM3DHead(
        [lin(k[0], token_dim, h, 1.0), lin(k[1], h, N_POSE, 1e-2)],
        [lin(k[2], token_dim, h, 1.0), lin(k[3], h, 3, 1e-3)],
        jnp.asarray(zero_pose_init()),
        cam0,
        centre=centre,
    )
