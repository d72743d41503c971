"""Per-image registration time on CPU, split into stages, for the torch and onnx backends.

Stages: preprocess (resize + normalise), network, softmax, keypoints (decoding), homography
(RANSAC, two passes), camera. The network is the default ``KaliCalibNet`` (its time does not
depend on the weights); post-processing runs on network-like logits built from 20 broadcast
cameras (disk targets × 20 + noise), since an untrained net detects nothing and would skip
RANSAC. Targets: post-processing ≤ 10 % of the total; onnx ≥ 1.3× eager.

It also measures both keypoint decoders on noisy heatmaps (mean official-metric error).

Usage: python benchmarks/bench_registration.py [--iters 8] [--size 960x540] [--no-onnx]
→ prints the figures, writes results/registration.json.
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

from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.registration.keypoints import softmax
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import Registrar, RegistrationConfig, register_heatmaps
from kalicalib.datasets.targets import frame_targets

POST = ("softmax", "keypoints", "homography", "camera")


def cameras(n: int, size, seed: int = 0) -> list[Camera]:
    """Broadcast-like poses (centre near the main camera spot, looking at either half)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        centre = [rng.uniform(1350, 1500), rng.uniform(2500, 4000), rng.uniform(-1500, -700)]
        target = [rng.choice([rng.uniform(300, 1000), rng.uniform(1800, 2500)]),
                  rng.uniform(500, 1000), 0]
        out.append(Camera.look_at(centre, target, rng.uniform(1.0, 2.5) * size[0], size,
                                  roll_deg=rng.uniform(-3, 3)))
    return out


def network_like_logits(camera: Camera, size, rng, noise: float, far_logit: float) -> np.ndarray:
    """Disk targets turned into logits: keypoint disks at +20, background at +10, keypoint
    channels elsewhere at ``far_logit``, plus Gaussian noise."""
    target = frame_targets(camera, PAPER_GRID, size)["target"]
    logits = np.where(target > 0, 20.0, far_logit).astype(np.float32)
    logits[-1] = np.where(target[-1] > 0, 10.0, 0.0)
    return logits + rng.normal(0, noise, logits.shape).astype(np.float32)


def measure_decoders(size, n: int = 20) -> dict:
    """Mean official error (cm) of both decoders on sharp and on diffuse noisy heatmaps."""
    cams = cameras(n, size, seed=1)
    gt = np.stack([c.P for c in cams])
    out = {}
    for regime, (noise, far) in {"sharp": (0.5, -5.0), "diffuse": (1.0, 6.0)}.items():
        rng = np.random.default_rng(2)
        probs = [softmax(network_like_logits(c, size, rng, noise, far)) for c in cams]
        for decoder in ("argmax", "channel"):
            regs = [register_heatmaps(p, PAPER_GRID, size, RegistrationConfig(decoder=decoder))
                    for p in probs]
            errors = per_image_errors_cm(np.stack([r.camera.P for r in regs]), gt, *size)
            out[f"{regime}/{decoder}"] = {"mean_error_cm": float(errors.mean()),
                                          "fallbacks": sum(not r.ok for r in regs)}
    return out


class _Replay:
    """Wraps a network: runs it (timed) but hands back prepared network-like logits."""

    def __init__(self, network, logits):
        self.network, self.logits, self.i = network, logits, 0

    def __call__(self, batch):
        real = self.network(batch)
        fake = self.logits[self.i % len(self.logits)]
        self.i += 1
        assert real.shape[1:] == fake.shape, (real.shape, fake.shape)
        return fake[None]


def time_backends(registrars: dict, logits, images, iters: int, rounds: int = 4) -> dict:
    """Blocks of ``iters / rounds`` runs per backend, in turn (A B A B …).

    Runs are not interleaved one by one: OpenMP (torch) and onnxruntime threads linger
    after a call and would slow the other backend's next call. Several rounds spread the
    drift of a shared machine's load over both backends.
    """
    rows = {name: [] for name in registrars}
    for registrar in registrars.values():
        registrar.network = _Replay(registrar.network, logits)
    for _ in range(rounds):
        for name, registrar in registrars.items():
            registrar.register(images[0])  # warm-up after the other backend
            for i in range(max(1, iters // rounds)):
                rows[name].append(registrar.register(images[i % len(images)]).timings_ms)
    out = {}
    for name, timings in rows.items():
        stages = {k: float(np.median([r[k] for r in timings])) for k in timings[0]}
        total = sum(stages.values())
        post = sum(stages[k] for k in POST)
        out[name] = {"stages_ms": stages, "total_ms": total, "post_ms": post,
                     "post_fraction": post / total,
                     "network_min_ms": float(min(r["network"] for r in timings)),
                     "total_min_ms": float(min(sum(r.values()) for r in timings))}
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iters", type=int, default=8)
    parser.add_argument("--size", default="960x540", help="input and image size WxH")
    parser.add_argument("--no-onnx", action="store_true")
    args = parser.parse_args()
    size = tuple(int(s) for s in args.size.split("x"))

    import torch

    from kalicalib.network.export import export_onnx
    from kalicalib.network.model import KaliCalibNet, NetConfig, count_parameters
    from kalicalib.network.weights import save_release

    torch.manual_seed(0)
    model = KaliCalibNet(NetConfig()).eval()
    rng = np.random.default_rng(0)
    cams = cameras(20, size)
    logits = [network_like_logits(c, size, rng, 0.5, -5.0) for c in cams]
    images = [np.random.default_rng(i).integers(0, 256, (size[1], size[0], 3), np.uint8)
              for i in range(4)]
    result = {"size": list(size), "iters": args.iters, "parameters": count_parameters(model),
              "torch_threads": torch.get_num_threads(),
              "machine": platform.processor() or platform.machine(),
              "load_average_1min_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        weights = Path(tmp) / "net.pt"
        meta = {"net": model.config.as_dict(), "grid": {}, "input_size": list(size)}
        save_release(model, meta, weights, fp16=False)
        registrars = {"torch": Registrar.from_checkpoint(weights)}
        if not args.no_onnx:
            onnx_path = Path(tmp) / "net.onnx"
            start = time.perf_counter()
            report = export_onnx(weights, onnx_path)
            result["onnx_export_s"] = time.perf_counter() - start
            result["onnx_max_abs_diff"] = report.max_abs_diff
            registrars["onnx"] = Registrar.from_checkpoint(onnx_path)
        result.update(time_backends(registrars, logits, images, args.iters))
    if "onnx" in result:
        t, o = result["torch"], result["onnx"]
        result["onnx_speedup_network"] = t["stages_ms"]["network"] / o["stages_ms"]["network"]
        result["onnx_speedup_total"] = t["total_ms"] / o["total_ms"]
        result["onnx_speedup_network_min"] = t["network_min_ms"] / o["network_min_ms"]
    result["load_average_1min_after"] = os.getloadavg()[0]
    result["decoders"] = measure_decoders(size)

    for name in ("torch", "onnx"):
        if name in result:
            r = result[name]
            parts = ", ".join(f"{k} {v:.1f}" for k, v in r["stages_ms"].items())
            print(f"{name:5s} median total {r['total_ms']:.0f} ms/image ({parts} ms); "
                  f"post-processing {100 * r['post_fraction']:.1f} % (target ≤ 10 %); "
                  f"fastest run {r['total_min_ms']:.0f} ms")
    if "onnx" in result:
        print(f"onnx speed-up (medians): network {result['onnx_speedup_network']:.2f}×, total "
              f"{result['onnx_speedup_total']:.2f}× (goal ≥ 1.3×); fastest runs: network "
              f"{result['onnx_speedup_network_min']:.2f}×; export "
              f"{result['onnx_export_s']:.0f} s, max abs diff {result['onnx_max_abs_diff']:.2g}")
    for key, value in result["decoders"].items():
        print(f"decoder {key:16s} mean error {value['mean_error_cm']:.2f} cm, "
              f"{value['fallbacks']} fallbacks")
    print(f"load average (1 min) {result['load_average_1min_before']:.1f} before, "
          f"{result['load_average_1min_after']:.1f} after, on {os.cpu_count()} cores")
    out = Path(__file__).parent / "results" / "registration.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
