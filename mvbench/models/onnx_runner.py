"""ONNX Runtime runner for :class:`~mvbench.models.topdown.TopDownModel` (CPU by default; CUDA and
TensorRT execution providers when the installed onnxruntime has them)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from mvbench.errors import InputError

_PROVIDERS = {"cpu": ["CPUExecutionProvider"],
              "cuda": ["CUDAExecutionProvider", "CPUExecutionProvider"],
              "tensorrt": ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"]}


def choose_providers(provider: str = "auto") -> list[str]:
    """Execution providers for ``provider`` among those this onnxruntime build has.

    ``auto``: CUDA when available, else CPU (TensorRT only when asked: it compiles an engine per
    input shape, minutes on first use).

    Raises:
        InputError: ``cuda`` or ``tensorrt`` asked for but not available.
    """
    import onnxruntime as ort

    have = set(ort.get_available_providers())
    if provider == "auto":
        return [p for p in _PROVIDERS["cuda"] if p in have]
    wanted = _PROVIDERS[provider]
    if wanted[0] not in have:
        raise InputError(None, f"provider={provider}: onnxruntime has only {', '.join(sorted(have))} "
                               f"(install onnxruntime-gpu for CUDA / TensorRT)")
    return [p for p in wanted if p in have]


class OnnxRunner:
    """An ONNX model with one image input ``[N, 3, H, W]``.

    Args:
        path: the ``.onnx`` file.
        provider: ``auto`` | ``cpu`` | ``cuda`` | ``tensorrt``.

    Raises:
        InputError: the file is missing, not a loadable ONNX model, or has no 4-D input.
    """

    def __init__(self, path: str | Path, provider: str = "auto", threads: int | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "ONNX model not found")
        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        if threads:
            opts.intra_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=choose_providers(provider))
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises several types for bad files
            raise InputError(self.path, f"not a loadable ONNX model ({type(exc).__name__}: {str(exc)[:200]})") from None
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise InputError(self.path, f"expected one image input (N, 3, H, W); the model has "
                                        f"{[(i.name, i.shape) for i in inputs]}")
        self.input_name = inputs[0].name
        n, c, h, w = inputs[0].shape
        self.fixed_batch = n if isinstance(n, int) and n > 0 else None
        self.input_wh = (w, h) if isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0 else None
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.providers = self.session.get_providers()
        st = self.path.stat()
        self.fingerprint = hashlib.sha1(f"{self.path.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()

    def __call__(self, x: np.ndarray) -> list[np.ndarray]:
        """Outputs for a batch (a graph with a fixed batch size is fed in pieces of that size)."""
        if self.fixed_batch is None:
            return self.session.run(None, {self.input_name: x})
        b, n = self.fixed_batch, len(x)
        parts = []
        for i in range(0, n, b):
            piece = x[i:i + b]
            if len(piece) < b:
                piece = np.concatenate([piece, np.zeros((b - len(piece),) + piece.shape[1:], piece.dtype)])
            parts.append([o[:min(b, n - i)] for o in self.session.run(None, {self.input_name: piece})])
        return [np.concatenate(o, axis=0) for o in zip(*parts)]
