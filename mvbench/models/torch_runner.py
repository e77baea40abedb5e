"""torch runner for :class:`~mvbench.models.topdown.TopDownModel`: a TorchScript file
(``torch.jit.save``) or an exported program (``torch.export.save``, ``.pt2``).

torch is the optional extra ``mvbench[torch]`` (pinned ``torch==2.13.0``, a CPU build; install a
CUDA build yourself for ``device=cuda``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvbench._digest import file_digest
from mvbench.errors import InputError


def _torch():
    try:
        import torch
    except ImportError:
        raise InputError(None, "torch: model specs need torch (pip install 'mvbench[torch]')") from None
    return torch


class TorchRunner:
    """A saved torch model taking ``[N, 3, H, W]`` float32 and returning a tensor or a tuple of them.

    Args:
        path: the saved model.
        device: ``cpu``, ``cuda`` or ``cuda:N`` (``auto`` is resolved by :mod:`mvbench.models.device`).
        threads: torch's intra-op threads for this process (None: torch's default).

    Attributes:
        device_used: ``torch cpu`` or ``torch cuda:N``; prefers_fixed_batch: on a GPU.

    Raises:
        InputError: torch missing, the file missing or not a TorchScript / exported program, or a
            CUDA device this torch build does not see.
    """

    input_wh = None  # torch files do not declare their input size: give input=WxH or a preset

    def __init__(self, path: str | Path, device: str = "cpu", threads: int | None = None) -> None:
        torch = _torch()
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "torch model not found")
        if device.startswith("cuda"):
            index = int(device.partition(":")[2] or 0)
            if not torch.cuda.is_available() or index >= torch.cuda.device_count():
                raise InputError(
                    None,
                    f"device {device}: this torch build sees "
                    f"{torch.cuda.device_count() if torch.cuda.is_available() else 'no'} CUDA device(s)",
                )
        if threads:
            torch.set_num_threads(int(threads))
        self.device = torch.device(device)
        self.device_used = f"torch {self.device}"
        self.prefers_fixed_batch = self.device.type == "cuda"
        errors = []
        self.module = None
        loaders = (self._load_script, self._load_export)
        for load in loaders[::-1] if self.path.suffix == ".pt2" else loaders:
            try:
                self.module = load(torch)
                break
            except Exception as exc:  # noqa: BLE001 - try the other format, report both
                errors.append(f"{type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ''}")
        if self.module is None:
            raise InputError(
                self.path, "neither a TorchScript file nor an exported program (" + "; ".join(errors) + ")"
            )
        self.fingerprint = file_digest(self.path)

    def _load_script(self, torch):
        import warnings

        with warnings.catch_warnings():  # torch 2.13 deprecates TorchScript; labs still ship it
            warnings.simplefilter("ignore", DeprecationWarning)
            m = torch.jit.load(str(self.path), map_location=self.device)
        m.eval()
        return m

    def _load_export(self, torch):
        return torch.export.load(str(self.path)).module().to(self.device)

    def __call__(self, x: np.ndarray) -> list[np.ndarray]:
        torch = _torch()
        with torch.inference_mode():
            out = self.module(torch.from_numpy(x).to(self.device))
        if isinstance(out, dict):
            out = list(out.values())
        if not isinstance(out, (list, tuple)):
            out = [out]
        return [o.detach().float().cpu().numpy() for o in out]
