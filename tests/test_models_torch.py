"""The torch: source (TorchScript and exported programs) through the same chain as the ONNX tests,
to <= 1 px against bright targets. Skipped only when the optional extra `mvbench[torch]` is absent."""

from collections.abc import Sequence

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install 'mvbench[torch]'")

from mvbench.errors import InputError  # noqa: E402
from mvbench.models.source import load_pose_source  # noqa: E402

import models_util as tm  # noqa: E402
from models_util import IMAGENET  # noqa: E402


def peak_torch_module(
    n_joints: int,
    input_wh: tuple[int, int],
    output: str = "heatmap",
    *,
    stride: int = 4,
    split: float = 2.0,
    coords: str = "centre",
    sigma_px: float = 2.0,
    channels: Sequence[int] | None = None,
    gain: float = 0.4,
) -> torch.nn.Module:
    """The same computation as :func:`models_util.peak_model` as a ``torch.nn.Module``."""
    W, H = input_wh
    ch = np.zeros(n_joints, int) if channels is None else np.asarray(channels, int)
    if output == "heatmap":
        w_out, h_out = W // stride, H // stride
    else:
        w_out, h_out = int(round(W * split)), int(round(H * split))
    gx = torch.from_numpy(tm.smoothing(W, tm.grid_positions(w_out, W, coords), sigma_px))
    gy = torch.from_numpy(tm.smoothing(H, tm.grid_positions(h_out, H, coords), sigma_px))
    gxx = torch.from_numpy(tm.smoothing(W, np.arange(W, dtype=np.float64), sigma_px))
    gyy = torch.from_numpy(tm.smoothing(H, np.arange(H, dtype=np.float64), sigma_px))
    index = torch.from_numpy(ch.astype(np.int64))

    class Peak(torch.nn.Module):
        def __init__(self):
            super().__init__()
            for name, t in (("gx", gx), ("gy", gy), ("gxx", gxx), ("gyy", gyy), ("index", index)):
                self.register_buffer(name, t)
            self.heatmap = output == "heatmap"
            self.gain = gain

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            r = torch.relu(x.index_select(1, self.index))  # [N, J, H, W]
            if self.heatmap:
                return self.gain * (self.gy.T @ (r @ self.gx))
            s = self.gyy.T @ r @ self.gxx
            return self.gain * (s.amax(dim=2) @ self.gx), self.gain * (s.amax(dim=3) @ self.gy)

    return Peak().eval()


def _trace(module, W, H):
    import warnings

    with warnings.catch_warnings():  # torch 2.13 marks TorchScript deprecated; labs still ship it
        warnings.simplefilter("ignore")
        return torch.jit.trace(module, torch.zeros(2, 3, H, W))


@pytest.mark.parametrize("decoder", ["heatmap", "simcc"])
@pytest.mark.parametrize("input_wh", [(192, 256), (288, 384)])
def test_torchscript_chain_within_one_pixel(tmp_path, decoder, input_wh):
    video, red, blue, box = tm.spot_video(tmp_path)
    module = peak_torch_module(17, input_wh, decoder, coords="mmpose", channels=[0] * 9 + [2] * 8)
    path = tmp_path / "m.pt"
    W, H = input_wh
    torch.jit.save(_trace(module, W, H), str(path))
    model = load_pose_source(
        f"torch:{path}:layout=coco17:input={W}x{H}:decoder={decoder}:coords=mmpose:batch=4:{IMAGENET}"
    )
    kp = tm.run_in_boxes(model, video, box).keypoints
    assert np.linalg.norm(kp[:, :9, :2] - red[:, None], axis=-1).max() <= 1.0
    assert np.linalg.norm(kp[:, 9:, :2] - blue[:, None], axis=-1).max() <= 1.0


def test_exported_program_matches_onnx(tmp_path):
    video, red, _, box = tm.spot_video(tmp_path, T=4)
    module = peak_torch_module(17, (192, 256), "heatmap")
    path = tmp_path / "m.pt2"
    ex = torch.export.export(
        module,
        (torch.zeros(2, 3, 256, 192),),
        dynamic_shapes=({0: torch.export.Dim("batch", min=1, max=64)},),
    )
    torch.export.save(ex, str(path))
    t = tm.run_in_boxes(
        load_pose_source(f"torch:{path}:layout=coco17:input=192x256:batch=3:{IMAGENET}"), video, box
    ).keypoints
    onnx_path = tm.peak_model(tmp_path / "m.onnx", 17, (192, 256), "heatmap")
    o = tm.run_in_boxes(
        load_pose_source(f"onnx:{onnx_path}:layout=coco17:batch=3:{IMAGENET}"), video, box
    ).keypoints
    assert np.abs(t - o).max() < 1e-3
    assert np.linalg.norm(t[..., :2] - red[:, None], axis=-1).max() <= 1.0


def test_torch_errors(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(InputError, match="neither a TorchScript file nor an exported program"):
        load_pose_source(f"torch:{tmp_path / 'junk.pt'}:layout=coco17:input=192x256")
    module = peak_torch_module(17, (192, 256))
    torch.jit.save(_trace(module, 192, 256), str(tmp_path / "m.pt"))
    with pytest.raises(InputError, match="give input=WxH"):
        load_pose_source(f"torch:{tmp_path / 'm.pt'}:layout=coco17")


def test_example_plugin_wraps_a_state_dict_model(tmp_path):
    """examples/torch_plugin.py as `module:`: same keypoints as its traced export run as `torch:`."""
    from pathlib import Path

    from mvbench.sources import resolve

    example = Path(__file__).resolve().parents[1] / "examples" / "torch_plugin.py"
    video, _, _, box = tm.spot_video(tmp_path, T=3)
    torch.manual_seed(0)
    import importlib.util

    spec = importlib.util.spec_from_file_location("torch_plugin_example", example)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    weights = tmp_path / "lab.pt"
    torch.save(mod.LabPoseNet().state_dict(), weights)
    plugin = resolve(f"mylab=module:{example}:make_source:weights='{weights}',batch=2")
    assert plugin.name == "mylab"
    a = tm.run_in_boxes(plugin, video, box).keypoints
    traced = mod.export(str(weights), str(tmp_path / "lab_traced.pt"))
    b = tm.run_in_boxes(
        load_pose_source(f"torch:{traced}:layout=coco17:input=192x256:coords=mmpose:{IMAGENET}"), video, box
    ).keypoints
    assert a.shape == (3, 17, 3) and np.isfinite(a).all()
    assert np.abs(a - b).max() < 1e-3


def test_torch_device_choice(tmp_path):
    from mvbench.models.device import parse_device

    module = peak_torch_module(17, (192, 256))
    torch.jit.save(_trace(module, 192, 256), str(tmp_path / "m.pt"))
    spec = f"torch:{tmp_path / 'm.pt'}:layout=coco17:input=192x256"
    assert load_pose_source(spec, device=parse_device("cpu")).device_used == "torch cpu"
    if not torch.cuda.is_available():
        assert load_pose_source(spec, device=parse_device("auto")).device_used == "torch cpu"
        with pytest.raises(InputError, match="device cuda:1: this torch build sees no CUDA device"):
            load_pose_source(spec, device=parse_device("cuda:1"))
        with pytest.raises(InputError, match="device cuda:0"):
            load_pose_source(spec + ":device=cuda")
