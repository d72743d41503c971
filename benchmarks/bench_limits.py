"""How far the network is from this machine's limit: sustained int8 and fp32 throughput.

Measures, in onnxruntime with its default threads (one per core):
- the sustained throughput (GOPS, 1 multiply-add = 2 operations) of a large GEMM
  (1024 × 1024 × 1024) and of a 3×3 convolution (64 → 64 channels, 4 × 68 × 120: the
  decoder's features of a batch of 4 at the bundled network's 480 × 272 input), each fp32
  and int8 (the network's recipe: QDQ, per-channel int8 weights, uint8 activations);
- the network's operations per frame, counted from the exported graph (Conv, ConvTranspose,
  MatMul and Gemm nodes, with ONNX shape inference at batch 1);
- the network's time per frame (batches of 4) in fp32 and int8, and so its throughput as a
  share of the convolution's (the network is nearly all convolutions).

Runs alternate fp32 and int8 and report medians, so that a shared machine's changing load
falls on both alike. Figures on a busy machine are lower bounds of what it can do.

Usage: nice -n 10 python benchmarks/bench_limits.py [--weights W] [--seconds 2] [--rounds 3]
→ prints the figures, writes results/limits.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                      QuantType, quantize_static)

from kalicalib.network.meta import weights_path
from kalicalib.registration.backends import cached_model

RESULTS = Path(__file__).parent / "results" / "limits.json"
GEMM = (1024, 1024, 1024)  # M, K, N
CONV = (4, 64, 64, 3, 68, 120)  # batch, C_in, C_out, kernel, H, W


def _session(data: bytes) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])


def _model(node, inputs, outputs, initializers) -> bytes:
    graph = helper.make_graph([node], "probe", inputs, outputs, initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    return model.SerializeToString()


def gemm_model() -> tuple[bytes, dict, float]:
    m, k, n = GEMM
    rng = np.random.default_rng(0)
    weight = numpy_helper.from_array(rng.standard_normal((k, n)).astype(np.float32), "w")
    data = _model(helper.make_node("MatMul", ["x", "w"], ["y"]),
                  [helper.make_tensor_value_info("x", TensorProto.FLOAT, [m, k])],
                  [helper.make_tensor_value_info("y", TensorProto.FLOAT, [m, n])], [weight])
    feed = {"x": rng.standard_normal((m, k)).astype(np.float32)}
    return data, feed, 2.0 * m * k * n


def conv_model() -> tuple[bytes, dict, float]:
    b, c_in, c_out, k, h, w = CONV
    rng = np.random.default_rng(1)
    weight = numpy_helper.from_array(
        (rng.standard_normal((c_out, c_in, k, k)) / np.sqrt(c_in * k * k)).astype(np.float32),
        "w")
    data = _model(helper.make_node("Conv", ["x", "w"], ["y"], pads=[k // 2] * 4),
                  [helper.make_tensor_value_info("x", TensorProto.FLOAT, [b, c_in, h, w])],
                  [helper.make_tensor_value_info("y", TensorProto.FLOAT, [b, c_out, h, w])],
                  [weight])
    feed = {"x": np.maximum(rng.standard_normal((b, c_in, h, w)), 0).astype(np.float32)}
    return data, feed, 2.0 * b * c_in * c_out * k * k * h * w


def quantised(data: bytes, feed: dict) -> bytes:
    """The network's int8 recipe applied to a probe model (calibrated on its own input)."""

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.items = iter([feed])

        def get_next(self):
            return next(self.items, None)

    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(data)
        quantize_static(str(src), str(dst), Reader(), quant_format=QuantFormat.QDQ,
                        per_channel=True, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax)
        return dst.read_bytes()


def sustained_s(session, feed: dict, seconds: float) -> float:
    """Median time of one run, over runs filling ``seconds`` (after one warm-up run)."""
    session.run(None, feed)
    times, start = [], time.perf_counter()
    while time.perf_counter() - start < seconds or len(times) < 3:
        t0 = time.perf_counter()
        session.run(None, feed)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def network_ops(data: bytes) -> dict:
    """Multiply-adds × 2 per frame of the exported network, by operator type."""
    model = onnx.load_from_string(data)
    for value in list(model.graph.input) + list(model.graph.output):
        for dim in value.type.tensor_type.shape.dim:
            if dim.dim_param:
                dim.dim_value = 1
    model = onnx.shape_inference.infer_shapes(model)
    shapes = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in [*model.graph.value_info, *model.graph.input, *model.graph.output]}
    shapes.update({t.name: list(t.dims) for t in model.graph.initializer})
    ops: dict[str, float] = {}
    for node in model.graph.node:
        if node.op_type == "Conv":
            n, c_out, h, w = shapes[node.output[0]]
            _, c_in_g, kh, kw = shapes[node.input[1]]
            macs = n * c_out * h * w * c_in_g * kh * kw
        elif node.op_type == "ConvTranspose":
            n, c_in, h, w = shapes[node.input[0]]
            _, c_out_g, kh, kw = shapes[node.input[1]]
            macs = n * c_in * h * w * c_out_g * kh * kw
        elif node.op_type in ("MatMul", "Gemm"):
            a, b = shapes.get(node.input[0]), shapes.get(node.input[1])
            if not a or not b:
                continue
            if node.op_type == "Gemm" and any(
                    attr.name == "transB" and attr.i for attr in node.attribute):
                b = b[::-1]
            macs = int(np.prod(a[:-1])) * a[-1] * b[-1]
        else:
            continue
        ops[node.op_type] = ops.get(node.op_type, 0.0) + 2.0 * macs
    return ops


def network_s(session, x: np.ndarray, seconds: float) -> float:
    """Seconds per frame of the network on batches of ``len(x)`` frames."""
    return sustained_s(session, {session.get_inputs()[0].name: x}, seconds) / len(x)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", help="checkpoint (default: the bundled model)")
    parser.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="alternating fp32/int8 rounds")
    args = parser.parse_args()

    probes = {"gemm": gemm_model(), "conv3x3": conv_model()}
    sessions = {(name, "fp32"): _session(data) for name, (data, _, _) in probes.items()}
    sessions.update({(name, "int8"): _session(quantised(data, feed))
                     for name, (data, feed, _) in probes.items()})
    path = weights_path(args.weights)
    models = {p: cached_model(path, p) for p in ("fp32", "int8")}
    if models["int8"].data is None:
        raise SystemExit(f"the int8 model was refused: {models['int8'].entry['check']}")
    nets = {p: _session(m.data) for p, m in models.items()}
    meta = json.loads({p.key: p.value for p in onnx.load_from_string(
        models["fp32"].data).metadata_props}["kalicalib_meta"])
    w, h = meta["input_size"]
    x = np.random.default_rng(2).standard_normal((4, 3, h, w)).astype(np.float32)

    times: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        for precision in ("fp32", "int8"):
            for name, (_, feed, _) in probes.items():
                times.setdefault(f"{name}_{precision}", []).append(
                    sustained_s(sessions[name, precision], feed, args.seconds))
            times.setdefault(f"network_{precision}", []).append(
                network_s(nets[precision], x, args.seconds))

    ops = network_ops(models["fp32"].data)
    ops_per_frame = sum(ops.values())
    result = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                          "processor": platform.processor(), "onnxruntime": ort.__version__,
                          "load_average_at_end": os.getloadavg()},
              "note": ("the machine was shared with other engineers' jobs while this ran: "
                       "figures are lower bounds, medians of alternating rounds"),
              "probes": {"gemm_MKN": GEMM, "conv_B_Cin_Cout_k_H_W": CONV},
              "network": {"input_size": [w, h], "batch": len(x),
                          "gops_per_frame": ops_per_frame / 1e9,
                          "gops_per_frame_by_op": {k: v / 1e9 for k, v in ops.items()}}}
    for precision in ("fp32", "int8"):
        peak = {name: probes[name][2] / np.median(times[f"{name}_{precision}"]) / 1e9
                for name in probes}
        net_s = float(np.median(times[f"network_{precision}"]))
        achieved = ops_per_frame / net_s / 1e9
        result[precision] = {
            "gemm_gops": peak["gemm"], "conv3x3_gops": peak["conv3x3"],
            "network_ms_per_frame": 1e3 * net_s, "network_gops": achieved,
            "network_share_of_conv_peak": achieved / peak["conv3x3"],
            "network_ms_at_conv_peak": 1e3 * ops_per_frame / (peak["conv3x3"] * 1e9),
            "runs_s": {k: v for k, v in times.items() if k.endswith(precision)}}
    result["int8_over_fp32"] = {
        "gemm": result["int8"]["gemm_gops"] / result["fp32"]["gemm_gops"],
        "conv3x3": result["int8"]["conv3x3_gops"] / result["fp32"]["conv3x3_gops"],
        "network": result["fp32"]["network_ms_per_frame"] / result["int8"]["network_ms_per_frame"]}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=1) + "\n")
    print(f"network: {ops_per_frame / 1e9:.2f} GOPS per frame at {w}x{h}")
    for precision in ("fp32", "int8"):
        r = result[precision]
        print(f"{precision}: GEMM {r['gemm_gops']:.1f} GOPS, conv {r['conv3x3_gops']:.1f} GOPS; "
              f"network {r['network_ms_per_frame']:.1f} ms/frame = {r['network_gops']:.1f} GOPS "
              f"= {100 * r['network_share_of_conv_peak']:.0f} % of the conv peak "
              f"({r['network_ms_at_conv_peak']:.1f} ms at the peak)")
    print(f"int8 / fp32: {result['int8_over_fp32']}")
    print(f"→ {RESULTS}")


if __name__ == "__main__":
    main()
