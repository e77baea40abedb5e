"""ONNX Runtime runner for :class:`~mvbench.models.topdown.TopDownModel` (CPU by default; CUDA and
TensorRT execution providers when the installed onnxruntime has them: :mod:`mvbench.models.device`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvbench._digest import file_digest
from mvbench.errors import InputError
from mvbench.models.device import GPU_PROVIDERS, onnx_providers


class OnnxRunner:
    """An ONNX model with one image input ``[N, 3, H, W]``.

    Args:
        path: the ``.onnx`` file.
        provider: ``auto`` | ``cpu`` | ``cuda`` | ``tensorrt``.
        threads: ONNX Runtime's intra-op threads (None: its default, one per core).
        device_index: the CUDA device of the GPU providers.

    Attributes:
        device_used: what runs the model, e.g. ``onnxruntime CPUExecutionProvider`` or
            ``onnxruntime CUDAExecutionProvider cuda:0``.
        prefers_fixed_batch: a GPU provider (a fixed input shape reuses its kernels and memory;
            TensorRT builds an engine per shape).
        fingerprint: the file's content digest.

    Raises:
        InputError: the file is missing, not a loadable ONNX model, has no 4-D input, or a GPU
            provider asked for by name did not start.
    """

    def __init__(
        self, path: str | Path, provider: str = "auto", threads: int | None = None, device_index: int = 0
    ) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "ONNX model not found")
        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        if threads:
            opts.intra_op_num_threads = int(threads)
        # idle pool threads sleep instead of spinning: the decode and crop threads of the pipeline
        # need those cores between batches (BENCHMARKS.md, predict)
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        providers = onnx_providers(provider, ort.get_available_providers(), device_index)
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=providers)
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises several types for bad files
            raise InputError(
                self.path, f"not a loadable ONNX model ({type(exc).__name__}: {str(exc)[:200]})"
            ) from None
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise InputError(
                self.path,
                f"expected one image input (N, 3, H, W); the model has {[(i.name, i.shape) for i in inputs]}",
            )
        self.input_name = inputs[0].name
        n, c, h, w = inputs[0].shape
        self.fixed_batch = n if isinstance(n, int) and n > 0 else None
        self.input_wh = (w, h) if isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0 else None
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.providers = self.session.get_providers()
        used = self.providers[0]
        if provider in ("cuda", "tensorrt") and used not in GPU_PROVIDERS:
            raise InputError(
                self.path,
                f"provider {provider}: onnxruntime started {used} instead (no CUDA device "
                f"visible, or its CUDA / cuDNN libraries are missing)",
            )
        on_gpu = used in GPU_PROVIDERS
        self.device_used = f"onnxruntime {used}" + (f" cuda:{device_index}" if on_gpu else "")
        self.prefers_fixed_batch = on_gpu
        self.fingerprint = file_digest(self.path)

    def __call__(self, x: np.ndarray) -> list[np.ndarray]:
        """Outputs for a batch (a graph with a fixed batch size is fed in pieces of that size)."""
        if self.fixed_batch is None:
            return self.session.run(None, {self.input_name: x})
        b, n = self.fixed_batch, len(x)
        parts = []
        for i in range(0, n, b):
            piece = x[i : i + b]
            if len(piece) < b:
                piece = np.concatenate([piece, np.zeros((b - len(piece),) + piece.shape[1:], piece.dtype)])
            parts.append([o[: min(b, n - i)] for o in self.session.run(None, {self.input_name: piece})])
        return [np.concatenate(o, axis=0) for o in zip(*parts)]
