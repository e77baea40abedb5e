"""Where a model runs: ``--device cpu|cuda[:N]|auto`` → ONNX Runtime execution providers or a torch
device, and the GPUs a local cluster's workers get.

| ``--device`` | ONNX Runtime (``onnx:``)                                               | torch (``torch:``)          |
| ------------ | ---------------------------------------------------------------------- | --------------------------- |
| ``cpu``      | ``CPUExecutionProvider``                                               | ``cpu``                     |
| ``cuda[:N]`` | ``CUDAExecutionProvider`` on device N (``TensorrtExecutionProvider`` first with the spec's ``provider=tensorrt``), CPU for the operators CUDA lacks | ``cuda:N``  |
| ``auto``     | CUDA when the installed onnxruntime has it and a device answers, else CPU | ``cuda:0`` when ``torch.cuda.is_available()``, else ``cpu`` |

Without ``--device`` the spec's own ``provider=`` / ``device=`` decide (the same words). A device
asked for by name that does not answer is an error, never a silent fall-back to the CPU; what
actually runs is reported by the runner's ``device_used`` (printed by ``mvbench predict``).

``cuda:N`` counts the devices the process sees: a worker started with ``CUDA_VISIBLE_DEVICES=3``
sees that GPU as ``cuda:0``. :func:`worker_gpus` splits the visible devices between local workers.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess

from mvbench.errors import InputError

_DEVICE = re.compile(r"^(cpu|auto|cuda)(?::(\d+))?$")


@dataclasses.dataclass(frozen=True)
class Device:
    """A parsed ``--device``: ``kind`` ``cpu`` | ``cuda`` | ``auto``, ``index`` the CUDA device."""

    kind: str
    index: int = 0

    def __str__(self) -> str:
        return f"cuda:{self.index}" if self.kind == "cuda" else self.kind


def parse_device(text: str, what: str = "--device") -> Device:
    """``cpu`` | ``cuda`` | ``cuda:N`` | ``auto`` → :class:`Device` (``what`` names the setting in
    the error).

    Raises:
        InputError: anything else.
    """
    m = _DEVICE.match(str(text).strip().lower())
    if not m or (m.group(2) is not None and m.group(1) != "cuda"):
        raise InputError(None, f"{what} must be cpu, cuda, cuda:N or auto, got {text!r}")
    return Device(m.group(1), int(m.group(2) or 0))


_ORT_CHAINS = {
    "cpu": ["CPUExecutionProvider"],
    "cuda": ["CUDAExecutionProvider", "CPUExecutionProvider"],
    "tensorrt": ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"],
}
GPU_PROVIDERS = ("CUDAExecutionProvider", "TensorrtExecutionProvider")


def onnx_providers(
    provider: str,
    available: list[str] | tuple[str, ...],
    device_index: int = 0,
) -> list[str | tuple[str, dict]]:
    """The ``providers`` argument of ``ort.InferenceSession`` for ``provider`` (``auto`` | ``cpu`` |
    ``cuda`` | ``tensorrt``) among the ``available`` ones, GPU providers on ``device_index``.

    ``auto``: CUDA when available, else CPU (TensorRT only when asked: it builds an engine per
    input shape, minutes on first use).

    Raises:
        InputError: ``cuda`` or ``tensorrt`` asked for but not in ``available``.
    """
    have = set(available)
    if provider == "auto":
        chain = [p for p in _ORT_CHAINS["cuda"] if p in have]
    else:
        chain = _ORT_CHAINS[provider]
        if chain[0] not in have:
            raise InputError(
                None,
                f"provider {provider}: onnxruntime has only {', '.join(sorted(have))} "
                f"(install onnxruntime-gpu for CUDA / TensorRT)",
            )
        chain = [p for p in chain if p in have]
    return [(p, {"device_id": int(device_index)}) if p in GPU_PROVIDERS else p for p in chain]


def provider_for(device: Device | None, spec_provider: str) -> tuple[str, int]:
    """``(provider, device index)`` for ONNX Runtime from ``--device`` (None: the spec's ``provider=``)."""
    if device is None or device.kind == "auto":
        return (spec_provider if device is None else "auto"), (0 if device is None else device.index)
    if device.kind == "cpu":
        return "cpu", 0
    return ("tensorrt" if spec_provider == "tensorrt" else "cuda"), device.index


def torch_device_for(device: Device | None, spec_device: str) -> str:
    """The torch device string from ``--device`` (None: the spec's ``device=``)."""
    text = spec_device if device is None else str(device)
    if text == "auto":
        import torch

        return "cuda:0" if torch.cuda.is_available() else "cpu"
    return text


def visible_gpus() -> list[str]:
    """The GPUs this process may hand out: ``CUDA_VISIBLE_DEVICES`` when set (its entries, ids or
    UUIDs), else one entry per line of ``nvidia-smi -L`` (none without the NVIDIA driver)."""
    env = os.environ.get("CUDA_VISIBLE_DEVICES")
    if env is not None:
        return [d.strip() for d in env.split(",") if d.strip() and d.strip() != "-1"]
    exe = shutil.which("nvidia-smi")
    if exe is None:
        return []
    try:
        out = subprocess.run([exe, "-L"], capture_output=True, text=True, timeout=30, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [str(i) for i, line in enumerate(line for line in out.splitlines() if line.startswith("GPU "))]


def worker_gpus(n_workers: int, gpus_per_worker: int, visible: list[str] | None = None) -> list[str]:
    """``CUDA_VISIBLE_DEVICES`` of each of ``n_workers`` local workers: consecutive groups of
    ``gpus_per_worker`` visible devices (one worker per device with 1).

    Raises:
        InputError: fewer visible devices than ``n_workers × gpus_per_worker``.
    """
    visible = visible_gpus() if visible is None else visible
    need = int(n_workers) * int(gpus_per_worker)
    if need > len(visible):
        raise InputError(
            None,
            f"--workers {n_workers} --gpus-per-worker {gpus_per_worker} needs {need} GPU(s); "
            f"{len(visible)} visible ({', '.join(visible) or 'none'})",
        )
    g = int(gpus_per_worker)
    return [",".join(visible[i * g : (i + 1) * g]) for i in range(int(n_workers))]
