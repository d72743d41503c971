"""Network runtimes for the registrar: eager PyTorch or onnxruntime, fp32 or int8.

Both are callables ``(B, 3, H, W) float32 → (B, C, H/4, W/4) logits`` with a ``meta``
mapping (:class:`~kalicalib.network.meta.ModelMeta`); both are optional dependencies
(torch is a dependency, onnxruntime the extra ``kalicalib[onnx]``), imported only when a
backend is built, so that either runtime works without the other.

``backend="auto"`` (the default for a ``.pt`` checkpoint on CPU) runs it with onnxruntime
when that is installed: the checkpoint is exported once (verified against eager,
:mod:`kalicalib.network.export`) into :func:`cache_dir` under its SHA-256, and by default
(``precision="int8"``) quantised once to static int8 (:mod:`.quantize`), which is used only
when its check against fp32, recorded in the cache entry, passed; otherwise the fp32 export
is used and the reason printed. Every cached file is checked against the digest its entry
records before it is run (:mod:`.onnx_cache`). A cached run never imports torch.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError, one_line, optional_import
from ..files import file_sha256
from ..network.meta import ONNX_META_KEY, ModelMeta
from . import int8_speed, onnx_cache, quantize
from .onnx_cache import cache_dir, say_once

BACKENDS = ("torch", "onnx", "auto")
PRECISIONS = ("int8", "fp32")
TORCH = "torch==2.13.0"  # the pinned build; on a GPU machine install its CUDA build
CACHE_ENV = onnx_cache.CACHE_ENV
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
        self.precision = "fp32"

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        with self.torch.inference_mode():
            x = self.torch.from_numpy(batch).to(self.device)
            return self.model(x).float().cpu().numpy()


class OnnxBackend:
    """An exported network (``kalicalib export``) run by onnxruntime."""

    def __init__(self, path, device: str = "cpu", data: bytes | None = None,
                 precision: str = "fp32"):
        """``path`` names the model in messages; ``data``, when given, is the serialised
        model itself (already checked), else the file is read."""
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
        where = repr(str(path))
        try:
            self.session = ort.InferenceSession(data if data is not None else str(path),
                                                options, providers=providers)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"{where}: not a readable ONNX model ({one_line(exc)})") from None
        self.input_name = self.session.get_inputs()[0].name
        self.precision = precision
        meta = self.session.get_modelmeta().custom_metadata_map
        if ONNX_META_KEY not in meta:
            raise InputError(f"{where}: ONNX model has no {ONNX_META_KEY!r} metadata "
                             "(export it with `kalicalib export`)")
        try:
            self.meta = json.loads(meta[ONNX_META_KEY])
        except ValueError as exc:
            raise InputError(f"{where}: its {ONNX_META_KEY!r} metadata is not JSON "
                             f"({one_line(exc)})") from None
        ModelMeta.from_dict({"net": {}, **self.meta} if isinstance(self.meta, dict)
                            else self.meta, where)

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self.input_name: batch})[0]


def cached_onnx(path: Path, precision: str = "int8") -> Path:
    """The file of the model ``--backend auto`` runs for checkpoint ``path`` at
    ``precision`` (the fp32 export where the int8 model was refused), made on first use, so
    that it can be made once before several processes start; a temporary file when the
    cache cannot be written."""
    model = cached_model(path, precision)
    if model.data is None:  # a recorded refusal of the int8 model
        model = cached_model(path)
    if model.path is not None:
        return model.path
    fd, name = tempfile.mkstemp(prefix="kalicalib-", suffix=".onnx")
    with os.fdopen(fd, "wb") as handle:
        handle.write(model.data)
    return Path(name)


def cached_model(path: Path, precision: str = "fp32") -> onnx_cache.CachedModel:
    """The ONNX export of checkpoint ``path`` at ``precision``, checked, from the cache (keyed
    by the checkpoint's SHA-256, so a retrained file is exported again), made on first use.

    For ``"int8"`` the entry may record a refusal (``data`` None, ``entry["check"]["reason"]``).
    """
    digest = file_sha256(path, "weights")
    name = f"{digest[:16]}-opset{EXPORT_OPSET}"
    expect = {"source_sha256": digest, "opset": EXPORT_OPSET}
    fp32 = onnx_cache.lookup(name, {**expect, "precision": "fp32"})
    if fp32 is None:
        export = optional_import("kalicalib.network.export", "kalicalib[onnx]")
        export.load_checkpoint(path)  # a bad weights file is its own error, before any notice
        print(f"kalicalib: exporting {path.name} to ONNX once → {cache_dir() / name}.onnx",
              file=sys.stderr)
        data, diff, _ = export.export_onnx_bytes(path, opset=EXPORT_OPSET, where=path)
        fp32 = onnx_cache.store(name, data, {**expect, "precision": "fp32",
                                             "max_abs_diff_vs_eager": diff})
    if precision == "fp32":
        return fp32
    return _cached_int8(path, name, expect, fp32)


def _cached_int8(path: Path, name: str, expect: dict,
                 fp32: onnx_cache.CachedModel) -> onnx_cache.CachedModel:
    expect = {**expect, "precision": "int8", "fp32_sha256": fp32.entry["onnx_sha256"],
              "recipe": quantize.RECIPE}
    found = onnx_cache.lookup(f"{name}-int8", expect)
    if found is not None:
        return found
    print(f"kalicalib: quantising {path.name} to int8 once and checking it against fp32 on "
          f"{quantize.CHECK_FRAMES} rendered frames", file=sys.stderr)
    meta = json.loads(_onnx_meta(fp32.data))
    data, check = quantize.build_int8(fp32.data, meta)
    return onnx_cache.store(f"{name}-int8", data, {**expect, "check": check})


def _onnx_meta(data: bytes) -> str:
    onnx = optional_import("onnx", "kalicalib[onnx]")
    props = {p.key: p.value for p in onnx.load_from_string(data).metadata_props}
    return props[ONNX_META_KEY]


def _onnx_backend(path: Path, device: str, precision: str, source: str):
    """onnxruntime on the cached export of checkpoint ``path`` (``source`` ``"pt"``) or of
    the ONNX file ``path`` itself (``"onnx"``, for int8 only)."""
    if precision == "int8":
        model = cached_model(path, "int8") if source == "pt" else _int8_of_onnx(path, device)
        if model.data is not None:
            return OnnxBackend(model.path or path, device, model.data, "int8")
        say_once(f"running {path.name} in fp32, not int8: its int8 model failed its check "
                 f"({model.entry.get('check', {}).get('reason', 'no reason recorded')})")
    if source == "onnx":
        return OnnxBackend(path, device)
    model = cached_model(path)
    return OnnxBackend(model.path or path, device, model.data)


def _int8_of_onnx(path: Path, device: str) -> onnx_cache.CachedModel:
    """The int8 model of the ONNX file ``path`` (checked, cached by its SHA-256)."""
    OnnxBackend(path, device)  # a readable model with kalicalib meta, else a one-line error
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    expect = {"source_sha256": digest, "precision": "int8", "recipe": quantize.RECIPE}
    name = f"{digest[:16]}-onnx-int8"
    found = onnx_cache.lookup(name, expect)
    if found is not None:
        return found
    print(f"kalicalib: quantising {path.name} to int8 once and checking it against fp32",
          file=sys.stderr)
    int8, check = quantize.build_int8(data, json.loads(_onnx_meta(data)))
    return onnx_cache.store(name, int8, {**expect, "check": check})


def _auto_backend(path: Path, device: str, precision: str):
    """onnxruntime on a cached export when it can run here, else eager torch (saying why)."""
    if device != "cpu":
        return TorchBackend(path, device)
    try:
        optional_import("onnxruntime", "kalicalib[onnx]")
        return _onnx_backend(path, device, precision, "pt")
    except Exception as exc:  # export or runtime trouble of any kind: torch still works
        backend = TorchBackend(path, device)  # unreadable weights: that error, not a notice
        say_once(f"running {path.name} with torch, not onnxruntime ({one_line(exc)})")
        return backend


def default_backend(path: Path, device: str = "cpu") -> str:
    """``"onnx"`` for an ``.onnx`` file, else ``"auto"`` on CPU and ``"torch"`` on a GPU."""
    if path.suffix.lower() == ".onnx":
        return "onnx"
    return "auto" if device == "cpu" else "torch"


def resolved_precision(path: Path, backend: str | None, device: str = "cpu",
                       precision: str | None = None) -> str:
    """The precision :func:`load_backend` asks for: ``precision``, by default ``"int8"``
    where ``auto`` runs a checkpoint on CPU, else ``"fp32"`` (InputError when impossible)."""
    backend = backend or default_backend(path, device)
    if backend not in BACKENDS:
        raise InputError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    if precision is None:
        precision = (_auto_precision(path) if backend == "auto"
                     and path.suffix.lower() != ".onnx" and device == "cpu" else "fp32")
    if precision not in PRECISIONS:
        raise InputError(f"precision: must be one of {PRECISIONS}, got {precision!r}")
    if precision == "int8" and (backend == "torch" or device != "cpu"):
        raise InputError(f"precision: int8 runs with onnxruntime on CPU (--backend auto or "
                         f"onnx, --device cpu), not with {backend} on {device}")
    return precision


def _auto_precision(path: Path) -> str:
    """``auto``'s default for checkpoint ``path`` on CPU: int8 where it pays on this CPU
    (:mod:`.int8_speed`); ``"int8"`` when the models cannot be made here (the backend then
    falls back and says why)."""
    chosen = int8_speed.precision_from_env()
    if chosen:
        return chosen
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size, str(cache_dir()))
    except OSError:
        key = None
    if key in _AUTO_PRECISION:  # predict asks before it loads: the answer once a process
        return _AUTO_PRECISION[key]
    try:
        optional_import("onnxruntime", "kalicalib[onnx]")
        fp32, int8 = cached_model(path), cached_model(path, "int8")
        w, h = json.loads(_onnx_meta(fp32.data))["input_size"]
    except Exception:  # export or runtime trouble: the backend reports it as before
        return "int8"
    chosen = int8_speed.default_precision(fp32, int8, (int(w), int(h)))
    if key is not None:
        _AUTO_PRECISION[key] = chosen
    return chosen


_AUTO_PRECISION: dict[tuple, str] = {}


def load_backend(path: Path, backend: str | None = None, device: str = "cpu",
                 precision: str | None = None):
    """The runtime for a weights file.

    ``backend`` defaults to :func:`default_backend`; ``"auto"`` prefers onnxruntime (see the
    module docstring). ``precision`` defaults to ``"int8"`` where ``auto`` runs a checkpoint
    on CPU, else ``"fp32"``; ``"int8"`` also quantises an ``.onnx`` file run by ``onnx``.
    """
    is_onnx = path.suffix.lower() == ".onnx"
    backend = backend or default_backend(path, device)
    precision = resolved_precision(path, backend, device, precision)
    if backend == "auto":
        return (_onnx_backend(path, device, precision, "onnx") if is_onnx
                else _auto_backend(path, device, precision))
    if backend == "onnx" and not is_onnx:
        raise InputError(f"{str(path)!r}: the onnx backend needs an .onnx file "
                         "(make one with `kalicalib export`)")
    if backend == "torch" and is_onnx:
        raise InputError(f"{str(path)!r}: an ONNX file needs --backend onnx")
    if backend == "onnx":
        return _onnx_backend(path, device, precision, "onnx")
    return TorchBackend(path, device)
