"""``kalicalib export``: the network as an ONNX file, verified against eager PyTorch.

The ONNX graph maps (B, 3, H, W) normalised images to (B, C, H/4, W/4) logits, exactly like
``KaliCalibNet.forward``; the batch dimension is dynamic, the image size fixed to the
checkpoint's ``input_size``. The checkpoint meta (grid, input size, mean camera) is stored as
JSON in the model's metadata (key :data:`~kalicalib.network.meta.ONNX_META_KEY`), so
``Registrar.from_checkpoint("model.onnx")`` needs nothing else.
"""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import InputError, optional_import
from ..files import atomic_write_bytes
from .meta import ONNX_META_KEY
from .weights import load_checkpoint


@dataclass(frozen=True)
class ExportReport:
    """Result of an export: the file and the verification against eager (float32 logits)."""

    path: Path
    max_abs_diff: float
    input_size: tuple[int, int]


def export_onnx(weights, onnx_path, opset: int = 18, tolerance: float = 1e-3,
                seed: int = 0) -> ExportReport:
    """Export a checkpoint to ONNX, then run both on random inputs and compare.

    Args:
        weights: a checkpoint or release file readable by :func:`~kalicalib.network.weights.load_checkpoint`.
        onnx_path: output file, written atomically.
        tolerance: largest acceptable max-abs difference of the logits.
    Raises:
        InputError: unreadable weights, or the exported model disagrees with eager.
    """
    data, diff, size = export_onnx_bytes(weights, opset, tolerance, seed, where=onnx_path)
    atomic_write_bytes(onnx_path, data)
    return ExportReport(Path(onnx_path), diff, size)


def export_onnx_bytes(weights, opset: int = 18, tolerance: float = 1e-3, seed: int = 0,
                      where=None) -> tuple[bytes, float, tuple[int, int]]:
    """:func:`export_onnx` into memory: ``(serialised model, max abs diff, (W, H))``;
    ``where`` names the output in messages."""
    onnx = optional_import("onnx", "kalicalib[onnx]")
    model, meta = load_checkpoint(weights, map_location="cpu")
    w, h = (int(s) for s in meta["input_size"])
    generator = torch.Generator().manual_seed(seed)
    example = torch.randn(2, 3, h, w, generator=generator)
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp) / "model.onnx"
        with torch.inference_mode(False), torch.no_grad(), _quiet_exporter():
            torch.onnx.export(_for_export(model), (example,), str(tmp_path), input_names=["images"],
                              output_names=["logits"], opset_version=opset,
                              dynamic_shapes=({0: torch.export.Dim.DYNAMIC},),
                              dynamo=True, external_data=False, verbose=False)
        proto = onnx.load(str(tmp_path))
    entry = proto.metadata_props.add()
    entry.key, entry.value = ONNX_META_KEY, json.dumps(meta)
    data = proto.SerializeToString()
    batch = torch.randn(3, 3, h, w, generator=generator)
    diff = _max_abs_diff(model, data, batch)
    if not diff <= tolerance:
        raise InputError(f"{str(where or weights)!r}: the exported model differs from eager by "
                         f"{diff:.3g} (> {tolerance:g}); not written")
    return data, diff, (w, h)


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter's warnings (torchvision ops it skips, deprecations) say nothing about
    this network, and the export is verified numerically below."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _for_export(model):
    """A copy of ``model`` with stride-1 transposed convolutions as plain convolutions.

    They compute the same thing (kernel flipped, in/out channels swapped, padding
    ``d (k − 1) − p``), but onnxruntime's ConvTranspose is slower than its Conv: measured
    51 → 26 ms (best of 12) for the 3×3 64-channel decoder layer at 960×540 on the 2-core
    CPU. (The stride-2 layers as Conv + DepthToSpace were slower: not done.) The export is
    still verified against the original eager model.
    """
    model = copy.deepcopy(model).eval()
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if (isinstance(child, nn.ConvTranspose2d) and child.stride == (1, 1)
                    and child.output_padding == (0, 0) and child.groups == 1):
                parent.add_module(name, _as_conv(child))
    return model


def _as_conv(deconv):
    k, d, p = deconv.kernel_size, deconv.dilation, deconv.padding
    padding = tuple(d[i] * (k[i] - 1) - p[i] for i in range(2))
    if min(padding) < 0:
        return deconv
    conv = nn.Conv2d(deconv.in_channels, deconv.out_channels, k, padding=padding, dilation=d,
                     bias=deconv.bias is not None)
    with torch.no_grad():
        conv.weight.copy_(deconv.weight.transpose(0, 1).flip(2, 3))
        if deconv.bias is not None:
            conv.bias.copy_(deconv.bias)
    return conv


def _max_abs_diff(model, onnx_bytes: bytes, batch) -> float:
    """Largest |eager − onnxruntime| over the logits of ``batch`` (B, 3, H, W)."""
    ort = optional_import("onnxruntime", "kalicalib[onnx]")
    session = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
    with torch.no_grad():
        eager = model(batch).numpy()
    ours = session.run(None, {session.get_inputs()[0].name: batch.numpy()})[0]
    if ours.shape != eager.shape:
        raise InputError(f"export: ONNX output shape {ours.shape} != eager {eager.shape}")
    return float(np.abs(ours - eager).max())


__all__ = ["export_onnx", "export_onnx_bytes", "ExportReport"]
