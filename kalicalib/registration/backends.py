"""Network runtimes for the registrar: eager PyTorch or onnxruntime.

Both are callables ``(B, 3, H, W) float32 → (B, C, H/4, W/4) logits`` with a ``meta``
mapping (:class:`~kalicalib.network.meta.ModelMeta`); both are optional dependencies
(torch is a dependency, onnxruntime the extra ``kalicalib[onnx]``), imported only when a
backend is built, so that either runtime works without the other.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError, one_line, optional_import
from ..network.meta import ONNX_META_KEY

BACKENDS = ("torch", "onnx")
TORCH = "torch==2.13.0"  # the pinned build; on a GPU machine install its CUDA build


class TorchBackend:
    """A kalicalib checkpoint or release file run by eager PyTorch."""

    def __init__(self, path, device: str = "cpu"):
        self.torch = optional_import("torch", TORCH)
        weights = optional_import("kalicalib.network.weights", TORCH)
        if device.startswith("cuda") and not self.torch.cuda.is_available():
            raise InputError(f"device: {device!r} asked for, but torch sees no CUDA device")
        model, self.meta = weights.load_checkpoint(path, map_location="cpu")
        self.device = self.torch.device(device)
        self.model = model.to(self.device).eval()

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        with self.torch.inference_mode():
            x = self.torch.from_numpy(batch).to(self.device)
            return self.model(x).float().cpu().numpy()


class OnnxBackend:
    """An exported network (``kalicalib export``) run by onnxruntime."""

    def __init__(self, path, device: str = "cpu"):
        ort = optional_import("onnxruntime", "kalicalib[onnx]")
        providers = ["CPUExecutionProvider"]
        if device.startswith("cuda"):
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise InputError(f"device: {device!r} asked for, but onnxruntime has no CUDA "
                                 "provider (install onnxruntime-gpu)")
            providers.insert(0, "CUDAExecutionProvider")
        options = ort.SessionOptions()
        # idle worker threads would otherwise spin and slow the post-processing down
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), options, providers=providers)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"{path}: not a readable ONNX model ({one_line(exc)})") from None
        self.input_name = self.session.get_inputs()[0].name
        meta = self.session.get_modelmeta().custom_metadata_map
        if ONNX_META_KEY not in meta:
            raise InputError(f"{path}: ONNX model has no {ONNX_META_KEY!r} metadata "
                             "(export it with `kalicalib export`)")
        self.meta = json.loads(meta[ONNX_META_KEY])

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self.input_name: batch})[0]


def load_backend(path: Path, backend: str | None = None, device: str = "cpu"):
    """The runtime for a weights file; ``backend`` defaults to the file's suffix."""
    is_onnx = path.suffix.lower() == ".onnx"
    backend = backend or ("onnx" if is_onnx else "torch")
    if backend not in BACKENDS:
        raise InputError(f"backend: must be 'torch' or 'onnx', got {backend!r}")
    if backend == "onnx" and not is_onnx:
        raise InputError(f"{path}: the onnx backend needs an .onnx file "
                         "(make one with `kalicalib export`)")
    if backend == "torch" and is_onnx:
        raise InputError(f"{path}: an ONNX file needs --backend onnx")
    return OnnxBackend(path, device) if backend == "onnx" else TorchBackend(path, device)
