"""Training-step throughput (img/s) and peak memory of the default KaliCalibNet.

CPU: batch 2 at 480×272 and at 960×540 (float32). CUDA, when available: batch 2 and 16 at
960×540 with AMP (bf16 where supported) and channels_last. Each case runs in a fresh
subprocess so that its peak resident memory (``ru_maxrss``) is its own; a step is forward +
weighted cross-entropy + backward + AdamW on random inputs and one-hot-ish targets.

Usage: python benchmarks/bench_train.py [--steps 3] [--threads N]
       → prints the figures, writes results/train.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

# (device, width, height, batch, encoder output stride); stride 8 is the DeepLab-style
# alternative layout, timed for comparison with the default (32).
CASES = [("cpu", 480, 272, 2, 32), ("cpu", 960, 540, 2, 32), ("cpu", 480, 272, 2, 8),
         ("cuda", 960, 540, 2, 32), ("cuda", 960, 540, 16, 32)]


def run_case(device: str, width: int, height: int, batch: int, stride: int, steps: int,
             threads: int) -> dict:
    import torch

    from kalicalib.network.loss import KaliCalibLoss
    from kalicalib.network.model import KaliCalibNet, NetConfig

    torch.manual_seed(0)
    torch.set_num_threads(threads)
    dev = torch.device(device)
    cuda = dev.type == "cuda"
    model = KaliCalibNet(NetConfig(output_stride=stride)).to(dev)
    if cuda:
        model = model.to(memory_format=torch.channels_last)
    criterion = KaliCalibLoss(94).to(dev)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    x = torch.randn(batch, 3, height, width, device=dev)
    if cuda:
        x = x.contiguous(memory_format=torch.channels_last)
    labels = torch.randint(0, 94, (batch, height // 4, width // 4), device=dev)
    target = torch.nn.functional.one_hot(labels, 94).permute(0, 3, 1, 2).float()
    dtype = (torch.bfloat16 if cuda and torch.cuda.is_bf16_supported() else torch.float16)
    scaler = torch.amp.GradScaler("cuda", enabled=cuda and dtype == torch.float16)

    def step():
        with torch.autocast(dev.type, dtype=dtype, enabled=cuda):
            logits = model(x)
        loss = criterion(logits, target)
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(optimizer)
        scaler.update()
        if cuda:
            torch.cuda.synchronize()

    rss_before_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    step()  # warm-up (allocator, cuDNN autotuning)
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    best = min(times)
    out = {"device": device, "input": f"{width}x{height}", "batch": batch,
           "output_stride": stride, "steps": steps,
           "threads": threads, "amp": str(dtype).replace("torch.", "") if cuda else "off",
           "step_s_best": best, "step_s_median": sorted(times)[len(times) // 2],
           "img_per_s": batch / best,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
           "rss_before_first_step_mb": rss_before_mb}
    if cuda:
        out["peak_gpu_mb"] = torch.cuda.max_memory_allocated() / 2 ** 20
        out["gpu"] = torch.cuda.get_device_name()
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3, help="timed steps per case")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--case", nargs=5, metavar=("DEVICE", "W", "H", "BATCH", "STRIDE"),
                        help=argparse.SUPPRESS)  # one case, in this process (internal)
    args = parser.parse_args()
    if args.case:
        device, w, h, b, stride = args.case
        print(json.dumps(run_case(device, int(w), int(h), int(b), int(stride), args.steps,
                                  args.threads)))
        return {}
    import torch

    results = []
    for device, w, h, b, stride in CASES:
        if device == "cuda" and not torch.cuda.is_available():
            results.append({"device": "cuda", "input": f"{w}x{h}", "batch": b,
                            "skipped": "no CUDA device"})
            print(f"cuda {w}x{h} bs {b}: skipped (no CUDA device)")
            continue
        done = subprocess.run([sys.executable, __file__, "--case", device, str(w), str(h), str(b),
                               str(stride), "--steps", str(args.steps), "--threads", str(args.threads)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            results.append({"device": device, "input": f"{w}x{h}", "batch": b,
                            "failed": done.stderr.strip().splitlines()[-1:]})
            print(f"{device} {w}x{h} bs {b}: failed ({done.stderr.strip()[-300:]})")
            continue
        r = json.loads(done.stdout.strip().splitlines()[-1])
        results.append(r)
        gpu = f", peak GPU {r['peak_gpu_mb']:.0f} MB" if "peak_gpu_mb" in r else ""
        print(f"{device} {w}x{h} bs {b} stride {stride} (amp {r['amp']}, {r['threads']} threads): "
              f"{r['step_s_best']:.2f} s/step, {r['img_per_s']:.2f} img/s, "
              f"peak RSS {r['peak_rss_mb']:.0f} MB{gpu}")
    summary = {"benchmark": "train step of the default KaliCalibNet (14.6 M parameters)",
               "machine": platform.processor() or platform.machine(),
               "torch": torch.__version__, "load_average_1min_at_end": os.getloadavg()[0],
               "cases": results}
    out = Path(__file__).parent / "results" / "train.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"written to {out}")
    return summary


if __name__ == "__main__":
    main()
