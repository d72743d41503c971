"""Network runtimes for the registrar: eager PyTorch or onnxruntime.

Both are callables ``(B, 3, H, W) float32 → (B, C, H/4, W/4) logits`` with a ``meta``
mapping (:class:`~kalicalib.network.meta.ModelMeta`); both are optional dependencies
(torch is a dependency, onnxruntime the extra ``kalicalib[onnx]``), imported only when a
backend is built, so that either runtime works without the other.

``backend="auto"`` runs a ``.pt`` checkpoint with onnxruntime on CPU when it is installed:
the checkpoint is exported once (verified against eager, :mod:`kalicalib.network.export`)
into :func:`cache_dir` under its SHA-256. On the 2-core CPU this registers a 960×540 frame
in 0.28 s instead of 0.43 s, and a cached run never imports torch (about 4 s of start-up).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError, one_line, optional_import
from ..files import file_sha256
from ..network.meta import ONNX_META_KEY

BACKENDS = ("torch", "onnx", "auto")
TORCH = "torch==2.13.0"  # the pinned build; on a GPU machine install its CUDA build
CACHE_ENV = "KALICALIB_CACHE"
EXPORT_OPSET = 18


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


def cache_dir() -> Path:
    """Where exported networks are kept: ``$KALICALIB_CACHE``, else
    ``$XDG_CACHE_HOME/kalicalib``, else ``~/.cache/kalicalib``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "kalicalib"


def cached_onnx(path: Path) -> Path:
    """The ONNX export of checkpoint ``path``: made on first use, then read from the cache
    (keyed by the checkpoint's SHA-256, so a retrained file is exported again)."""
    digest = file_sha256(path, "weights")[:16]
    out = cache_dir() / f"{digest}-opset{EXPORT_OPSET}.onnx"
    if not out.is_file():
        export = optional_import("kalicalib.network.export", "kalicalib[onnx]")
        print(f"kalicalib: exporting {path.name} to ONNX once → {out}", file=sys.stderr)
        out.parent.mkdir(parents=True, exist_ok=True)
        export.export_onnx(path, out, opset=EXPORT_OPSET)
    return out


def _auto_backend(path: Path, device: str):
    """onnxruntime on a cached export when it can run here, else eager torch (saying why)."""
    if device != "cpu":
        return TorchBackend(path, device)
    try:
        optional_import("onnxruntime", "kalicalib[onnx]")
        return OnnxBackend(cached_onnx(path), device)
    except Exception as exc:  # export or runtime trouble of any kind: torch still works
        print(f"kalicalib: running {path.name} with torch, not onnxruntime ({one_line(exc)})",
              file=sys.stderr)
        return TorchBackend(path, device)


def load_backend(path: Path, backend: str | None = None, device: str = "cpu"):
    """The runtime for a weights file; ``backend`` defaults to the file's suffix, ``"auto"``
    prefers onnxruntime (see the module docstring)."""
    is_onnx = path.suffix.lower() == ".onnx"
    backend = backend or ("onnx" if is_onnx else "torch")
    if backend not in BACKENDS:
        raise InputError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return OnnxBackend(path, device) if is_onnx else _auto_backend(path, device)
    if backend == "onnx" and not is_onnx:
        raise InputError(f"{path}: the onnx backend needs an .onnx file "
                         "(make one with `kalicalib export`)")
    if backend == "torch" and is_onnx:
        raise InputError(f"{path}: an ONNX file needs --backend onnx")
    return OnnxBackend(path, device) if backend == "onnx" else TorchBackend(path, device)
