"""Top-down pose model configuration, presets, and the ``onnx:`` / ``torch:`` spec syntax.

Spec: ``onnx:PATH[:key=value|:flag]...`` (``torch:`` the same), e.g.
``onnx:model.onnx:layout=coco17:input=192x256:decoder=heatmap:mean=0,0,0:std=1,1,1``.

| key          | meaning                                                                   |
| ------------ | ------------------------------------------------------------------------- |
| ``preset``   | a name in :data:`PRESETS`; the other keys override it                    |
| ``layout``   | keypoint layout of the output (``coco17``, ``goliath308``, …)             |
| ``input``    | model input ``WxH`` px (W first, as mmpose writes ``input_size``)         |
| ``decoder``  | ``heatmap`` or ``simcc``                                                  |
| ``mean``, ``std`` | per channel, in 0–255 units, in the model's channel order          |
| ``rgb`` / ``bgr`` | flag: feed RGB (frames are decoded BGR) / feed BGR                   |
| ``padding``, ``aspect`` | crop padding (1.25) and W/H (default: input W/H)            |
| ``coords``   | pixel convention ``centre`` / ``mmpose`` / ``udp`` (:mod:`mvbench.models.affine`) |
| ``refine``   | heatmap sub-pixel step ``dark`` / ``quadratic`` / ``none``; ``blur`` its σ |
| ``split``    | SimCC bins per input pixel (``simcc_split_ratio``, 2.0 for RTMPose)        |
| ``batch``    | crops per inference call (default 16)                                     |
| ``pad``      | ``1``: every call gets exactly ``batch`` crops, the last batch padded with black crops; ``0``: the last call is smaller (default: pad on GPU runtimes, which prefer fixed shapes) |
| ``threads``  | the runtime's intra-op threads (default: its own, one per core)           |
| ``video``, ``video_threads`` | frame reader ``opencv`` (default) or ``pyav``, and its decoding threads (0: the library's choice) — :mod:`mvbench.video` |
| ``boxes``    | where person boxes come from in ``mvbench evaluate`` (:mod:`mvbench.models.boxes`; default the ``sapiens`` keypoints) |
| ``provider`` | ONNX Runtime: ``auto`` (CUDA when present, else CPU), ``cpu``, ``cuda``, ``tensorrt`` |
| ``device``   | torch: ``cpu`` (default), ``cuda``, ``cuda:N`` or ``auto``                |

The spec follows the one grammar of model specs (:mod:`mvbench.sources.spec`): the path is every
part before the first option, so a Windows drive letter or a ``:`` in a path stays in it; option
values cannot hold ``:``. ``mvbench predict --device`` overrides ``provider`` and ``device``
(:mod:`mvbench.models.device`). :func:`absolute_spec` makes the path absolute, so a spec means the
same file in a process with another working directory.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from mvbench.errors import InputError
from mvbench.sources.spec import Spec, parse_spec

#: the bare words an ``onnx:`` / ``torch:`` spec accepts as options
FLAGS = ("rgb", "bgr")

IMAGENET_MEAN_255 = (123.675, 116.28, 103.53)  # RGB, 0–255 units
IMAGENET_STD_255 = (58.395, 57.12, 57.375)


@dataclasses.dataclass(frozen=True)
class PoseConfig:
    """How to cut, normalise and decode for one top-down 2D model (see the module table)."""

    layout: str | None = None
    input_wh: tuple[int, int] | None = None
    decoder: str | None = None
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rgb: bool = False
    padding: float = 1.25
    aspect: float | None = None
    coords: str = "centre"
    refine: str = "dark"
    blur: float = 2.0
    split: float = 2.0
    batch: int = 16
    pad: bool | None = None
    threads: int | None = None
    video: str = "opencv"
    video_threads: int = 0
    boxes: str = "sapiens"
    provider: str = "auto"
    device: str = "cpu"

    @property
    def crop_aspect(self) -> float:
        return self.aspect if self.aspect else self.input_wh[0] / self.input_wh[1]


@dataclasses.dataclass(frozen=True)
class Preset:
    """A published model family's preprocessing, with where it is documented."""

    config: dict
    source: str


_MMPOSE_NORM = dict(mean=IMAGENET_MEAN_255, std=IMAGENET_STD_255, rgb=True)
_RTM = (
    "mmpose data_preprocessor (mean/std, bgr_to_rgb=True), codec SimCCLabel(simcc_split_ratio=2.0), "
    "GetBBoxCenterScale(padding=1.25) + TopdownAffine (non-UDP warp)"
)


def _simcc(layout: str, input_wh: tuple[int, int], what: str) -> Preset:
    """An RTMPose-family preset (they share preprocessing and SimCC decoding)."""
    return Preset(
        dict(layout=layout, input_wh=input_wh, decoder="simcc", split=2.0, coords="mmpose", **_MMPOSE_NORM),
        f"{what}: {_RTM}",
    )


PRESETS: dict[str, Preset] = {
    "rtmpose-256x192": _simcc(
        "coco17", (192, 256), "RTMPose body, mmpose projects/rtmpose rtmpose-*_coco-256x192.py"
    ),
    "rtmpose-384x288": _simcc(
        "coco17", (288, 384), "RTMPose body, mmpose projects/rtmpose rtmpose-*_coco-384x288.py"
    ),
    "rtmw-256x192": _simcc(
        "coco_wholebody133",
        (192, 256),
        "RTMW whole-body, mmpose projects/rtmpose rtmw-*_cocktail14-256x192.py",
    ),
    "rtmw-384x288": _simcc(
        "coco_wholebody133",
        (288, 384),
        "RTMW whole-body, mmpose projects/rtmpose rtmw-*_cocktail14-384x288.py",
    ),
    "dwpose-384x288": _simcc(
        "coco_wholebody133", (288, 384), "DWPose (RTMPose-l distilled, dw-ll_ucoco_384.onnx)"
    ),
    "vitpose-256x192": Preset(
        dict(
            layout="coco17",
            input_wh=(192, 256),
            decoder="heatmap",
            coords="udp",
            refine="dark",
            blur=2.0,
            **_MMPOSE_NORM,
        ),
        "ViTPose, mmpose td-hm_ViTPose-*_8xb64-210e_coco-256x192.py: UDPHeatmap "
        "(input 192x256, heatmap 48x64), UDP warp, DARK-UDP refinement (blur kernel 11), "
        "ImageNet mean/std 0-255, bgr_to_rgb=True",
    ),
    "sapiens-1024x768": Preset(
        dict(
            layout="goliath308",
            input_wh=(768, 1024),
            decoder="heatmap",
            coords="udp",
            refine="dark",
            blur=2.0,
            **_MMPOSE_NORM,
        ),
        "Sapiens pose (facebookresearch/sapiens pose/configs/sapiens_pose/goliath/"
        "sapiens_*-210e_goliath-1024x768.py): UDPHeatmap input 768x1024 → heatmap 192x256, "
        "308 Goliath keypoints, ImageNet mean/std 0-255, RGB",
    ),
    "sapiens-dense-1024x768": Preset(
        dict(input_wh=(768, 1024), **_MMPOSE_NORM),
        "Sapiens depth / normal / seg (facebookresearch/sapiens lite demos): input "
        "1024x768 (H x W), ImageNet mean/std 0-255, RGB; here cut top-down like the pose",
    ),
}

_FLOAT_KEYS = {"padding", "aspect", "blur", "split"}
_INT_KEYS = {"batch": 1, "threads": 1, "video_threads": 0}  # name: smallest value
_CHOICES = {
    "decoder": ("heatmap", "simcc"),
    "coords": ("centre", "mmpose", "udp"),
    "refine": ("dark", "quadratic", "none"),
    "provider": ("auto", "cpu", "cuda", "tensorrt"),
    "video": ("opencv", "pyav"),
}


def parse_pose_spec(spec: str | Spec) -> tuple[str, str, PoseConfig]:
    """``onnx:PATH:k=v:flag…`` → ``(kind, path, PoseConfig)``.

    Raises:
        InputError: no path, unknown key, preset or value (the message names the spec).
    """
    parsed = spec if isinstance(spec, Spec) else parse_spec(spec, FLAGS)
    kind, path, spec = parsed.kind, parsed.target, parsed.text
    if not path:
        raise InputError(None, f"model spec {spec!r}: no model path ({kind}:PATH[:key=value...])")
    kv: dict[str, str] = {}
    for key, value in parsed.options.items():
        if value is True:  # the flags
            kv["rgb"] = "1" if key == "rgb" else "0"
        else:
            kv[key] = value
    settings: dict = {}
    if "preset" in kv:
        name = kv.pop("preset")
        if name not in PRESETS:
            raise InputError(
                None, f"model spec {spec!r}: unknown preset {name!r}; known: {', '.join(PRESETS)}"
            )
        settings.update(PRESETS[name].config)
    fields = {f.name for f in dataclasses.fields(PoseConfig)}
    for key, value in kv.items():
        name = "input_wh" if key == "input" else key
        if name not in fields:
            raise InputError(
                None,
                f"model spec {spec!r}: unknown option {key!r}; known: "
                f"preset, input, {', '.join(sorted(fields - {'input_wh'}))}",
            )
        settings[name] = _value(spec, name, value)
    return kind, path, PoseConfig(**settings)


def _value(spec: str, name: str, value: str):
    try:
        if name == "input_wh":
            w, h = value.lower().split("x")
            out = (int(w), int(h))
            if min(out) < 1:
                raise ValueError
            return out
        if name in ("mean", "std"):
            vals = tuple(float(v) for v in value.split(","))
            if len(vals) != 3 or (name == "std" and min(vals) <= 0):
                raise ValueError
            return vals
        if name == "rgb":
            return value.lower() in ("1", "true", "yes")
        if name == "pad":
            if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError
            return value.lower() in ("1", "true", "yes")
        if name in _INT_KEYS:
            b = int(value)
            if b < _INT_KEYS[name]:
                raise ValueError
            return b
        if name == "device":
            from mvbench.models.device import parse_device

            return str(parse_device(value, f"model spec {spec!r}: device"))
        if name in _FLOAT_KEYS:
            v = float(value)
            if v <= 0 and name != "blur":
                raise ValueError
            return v
    except ValueError:
        raise InputError(None, f"model spec {spec!r}: bad value {value!r} for {name}") from None
    if name in _CHOICES and value not in _CHOICES[name]:
        raise InputError(
            None, f"model spec {spec!r}: {name} must be one of {', '.join(_CHOICES[name])}, got {value!r}"
        )
    return value


def absolute_spec(spec: str) -> str:
    """``onnx:`` / ``torch:`` spec with its model path (and a ``boxes=`` file) made absolute against
    this process's working directory; other specs unchanged."""
    kind, sep, _ = spec.partition(":")
    if kind not in ("onnx", "torch") or not sep:
        return spec
    from mvbench.models.boxes import absolute_boxes

    parsed = parse_spec(spec, FLAGS)
    path = str(Path(parsed.target).expanduser().absolute()) if parsed.target else ""
    options = {
        k: absolute_boxes(v) if k == "boxes" and v is not True else v for k, v in parsed.options.items()
    }
    return Spec(kind, path, options).format()


def absolute_model_spec(spec: str) -> str:
    """``spec`` with its file paths absolute (``onnx:``/``torch:`` model and ``boxes=`` file, a
    ``module:`` ``.py`` file), so it names the same files in a worker with another working directory."""
    if spec.startswith("module:"):
        from mvbench.sources.module import absolute_module_spec

        return absolute_module_spec(spec)
    return absolute_spec(spec)
