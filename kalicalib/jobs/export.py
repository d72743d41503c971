"""``kalicalib export``: the network as ONNX, verified against eager PyTorch."""

from __future__ import annotations

from ..network.export import export_onnx
from ..network.meta import weights_path


def run(args) -> int:
    """``kalicalib export``."""
    report = export_onnx(weights_path(args.weights), args.onnx, opset=args.opset)
    w, h = report.input_size
    print(f"exported {report.path} (input {w}x{h}); max abs diff vs eager: "
          f"{report.max_abs_diff:.3g}")
    return 0
