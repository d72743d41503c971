"""GPU latency and throughput of the bundled and the new model, and the new model's FIBA
appearance hold-out figure, inside one short device command.

For each model (the bundled release and ``--new``, the GPU run's ``best.pt``), at the input
size its meta names, the network alone (input already on the device, output left there):

- batch 1 latency (median and 90th percentile ms) and batch ``--throughput-batch``
  throughput (images/s), for eager fp32, eager bf16 autocast + channels-last,
  ``torch.compile`` of the bf16 model, and onnxruntime's CUDA provider where the installed
  onnxruntime has one (fp32, numpy in and out: the copies are timed too);
- each stage runs only if the time left (``--budget-s`` from the start of this process)
  covers its estimate; a skipped stage says why. Order: eager and bf16 for both models,
  the hold-out preview, then ``torch.compile`` and onnxruntime (their compile and export
  times are the least certain).

The hold-out preview: the new model registers the appearance hold-out set of
``benchmarks/eval_ood.py`` (the 164 ``dsr_val.json`` poses, the hold-out families, seed
990001, FIBA) with the default post-processing (``RegistrationConfig()``), the network on the
GPU, frames shared among ``--holdout-workers`` processes. The acceptance figure stays the
CPU measurement of ``eval_ood.py`` on the joined file; this one is its preview.

Writes ONE results file, ``--out/gpu_bench.json`` (default benchmarks/results/), naming
the card. Usage: python benchmarks/gpu/bench_gpu.py [--new /tmp/gpu_run/best.pt] [--out DIR]
"""

from __future__ import annotations

import time

START = time.monotonic()

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from kalicalib.challenge import read_ground_truth_P  # noqa: E402
from kalicalib.files import file_sha256, read_image, write_json  # noqa: E402
from kalicalib.metric import per_image_errors_cm, summarize  # noqa: E402
from kalicalib.network.meta import weights_path  # noqa: E402
from kalicalib.network.weights import load_checkpoint  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
HELD_OUT_SEED = 990001  # benchmarks/eval_ood.py's
HOLDOUT_PLACES = (REPO / "benchmarks" / "gpu" / "carry" / "poses" / "dsr_val.json",
                  REPO.parent / "shared" / "data" / "poses" / "dsr_val.json")
ESTIMATE_S = {"eager": 10, "bf16": 10, "compile": 75, "onnx": 45, "holdout": 70}


def left() -> float:
    return ARGS.budget_s - (time.monotonic() - START)


def log(message: str) -> None:
    print(f"[{time.monotonic() - START:6.1f} s] {message}", flush=True)


def sync(dev) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def timed(call, dev, seconds: float, warmup: int = 3, least: int = 5) -> np.ndarray:
    """Seconds per call after ``warmup`` calls, for ``seconds`` (at least ``least`` calls)."""
    for _ in range(warmup):
        call()
    sync(dev)
    times, end = [], time.perf_counter() + seconds
    while time.perf_counter() < end or len(times) < least:
        t0 = time.perf_counter()
        call()
        sync(dev)
        times.append(time.perf_counter() - t0)
    return np.array(times)


def figures(call_for_batch, dev, batches, seconds) -> dict:
    """Latency at batch 1 and throughput at the larger batch of ``call_for_batch(b)``."""
    one = timed(call_for_batch(1), dev, seconds)
    many_batch = batches[1]
    many = timed(call_for_batch(many_batch), dev, seconds)
    return {"batch1_ms_median": 1e3 * float(np.median(one)),
            "batch1_ms_p90": 1e3 * float(np.percentile(one, 90)),
            "throughput_batch": many_batch,
            "throughput_img_per_s": many_batch / float(np.median(many)),
            "calls_timed": [len(one), len(many)]}


STAGES = {  # key: (name, bf16 autocast + channels-last, compiled)
    "eager": ("eager fp32", False, False),
    "bf16": ("eager bf16 autocast, channels-last", True, False),
    "compile": ("torch.compile, bf16 autocast, channels-last", True, True),
}


def torch_case(key: str, model, size, dev, args) -> dict:
    """One stage of :data:`STAGES` for ``model`` (fp32 weights, on ``dev``)."""
    name, fast, compiled = STAGES[key]
    if fast and not (dev.type == "cuda" and torch.cuda.is_bf16_supported()):
        return {"case": name, "skipped": "bf16 needs a CUDA device that supports it"}
    if compiled and args.no_compile:
        return {"case": name, "skipped": "--no-compile"}
    if left() < ESTIMATE_S[key]:
        return {"case": name, "skipped": f"time: {left():.0f} s left"}
    w, h = size
    fmt = torch.channels_last if fast else torch.contiguous_format
    inputs = {b: torch.randn(b, 3, h, w, device=dev).contiguous(memory_format=fmt)
              for b in (1, args.throughput_batch)}
    net = model.to(memory_format=fmt)
    if compiled:
        net = torch.compile(net)

    def for_batch(b):
        def call():
            with torch.inference_mode(), torch.autocast(dev.type, dtype=torch.bfloat16,
                                                        enabled=fast):
                net(inputs[b])
        return call

    t0 = time.monotonic()
    try:
        r = {"case": name, **figures(for_batch, dev, (1, args.throughput_batch), args.seconds)}
    except Exception as exc:  # a failed stage is recorded, the others go on
        r = {"case": name, "failed": f"{type(exc).__name__}: {str(exc)[:300]}"}
    r["stage_s"] = time.monotonic() - t0
    model.to(memory_format=torch.contiguous_format)
    return r


def describe(r: dict) -> str:
    if "skipped" in r or "failed" in r:
        return f"{r['case']}: {r.get('skipped') or r.get('failed')}"
    return (f"{r['case']}: batch 1 {r['batch1_ms_median']:.2f} ms (p90 {r['batch1_ms_p90']:.2f}),"
            f" batch {r['throughput_batch']} {r['throughput_img_per_s']:.0f} img/s")


def onnx_case(weights: Path, size, dev, args) -> dict:
    name = "onnxruntime CUDA provider, fp32"
    try:
        import onnxruntime as ort
    except ImportError:
        return {"case": name, "skipped": "onnxruntime is not installed"}
    if dev.type != "cuda" or "CUDAExecutionProvider" not in ort.get_available_providers():
        return {"case": name, "skipped": "onnxruntime has no CUDA provider here "
                f"(providers: {ort.get_available_providers()})"}
    if left() < ESTIMATE_S["onnx"]:
        return {"case": name, "skipped": f"time: {left():.0f} s left"}
    from kalicalib.network.export import export_onnx

    t0 = time.monotonic()
    try:
        path = Path(tempfile.mkdtemp()) / "model.onnx"
        export_onnx(weights, path)
        session = ort.InferenceSession(str(path), providers=["CUDAExecutionProvider"])
        feed = session.get_inputs()[0].name
        w, h = size
        inputs = {b: np.random.default_rng(0).standard_normal((b, 3, h, w)).astype(np.float32)
                  for b in (1, args.throughput_batch)}
        r = {"case": name, **figures(lambda b: lambda: session.run(None, {feed: inputs[b]}),
                                     torch.device("cpu"), (1, args.throughput_batch),
                                     args.seconds)}
    except Exception as exc:
        r = {"case": name, "failed": f"{type(exc).__name__}: {str(exc)[:300]}"}
    r["stage_s"] = time.monotonic() - t0
    return r


# ------------------------------------------------------------------------------ hold-out
def _register_share(task) -> list:
    """One process's frames: (index, P, ok, ms) with the network on ``device``."""
    weights, folder, indices, device = task
    from kalicalib.registration import Registrar

    registrar = Registrar.from_checkpoint(weights, device=device, backend="torch")
    out = []
    for i in indices:
        t0 = time.perf_counter()
        reg = registrar.register(read_image(Path(folder) / "images" / f"{i}.png"))
        out.append((i, reg.camera.P, reg.ok, 1e3 * (time.perf_counter() - t0)))
    return out


def holdout(weights: Path, dev, args) -> dict:
    poses = next((p for p in HOLDOUT_PLACES if p.is_file()), None)
    if poses is None:
        return {"skipped": f"dsr_val.json not found in {[str(p) for p in HOLDOUT_PLACES]}"}
    if left() < ESTIMATE_S["holdout"] and not args.holdout_frames:
        return {"skipped": f"time: {left():.0f} s left"}
    t0 = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix="gpu_holdout_"))
    entries = json.loads(poses.read_text())
    if args.holdout_frames:
        entries = entries[:1 + args.holdout_frames]  # the size header, then the views
    subset = work / "poses.json"
    subset.write_text(json.dumps(entries))
    folder = work / "frames"
    subprocess.run([sys.executable, "-m", "kalicalib.cli", "render", "--poses", str(subset),
                    "--appearance", "holdout", "--seed", str(HELD_OUT_SEED), "--out",
                    str(folder), "--court", "fiba", "--quiet"], check=True)
    size, gt = read_ground_truth_P(folder / "ground_truth.json")
    rendered_s = time.monotonic() - t0
    shares = [list(range(len(gt)))[k::args.holdout_workers] for k in range(args.holdout_workers)]
    tasks = [(str(weights), str(folder), s, str(dev)) for s in shares if s]
    if len(tasks) == 1:
        rows = _register_share(tasks[0])
    else:
        with multiprocessing.get_context("spawn").Pool(len(tasks)) as pool:
            rows = [r for share in pool.map(_register_share, tasks) for r in share]
    rows.sort(key=lambda r: r[0])
    errors = per_image_errors_cm(np.stack([r[1] for r in rows]), gt, *size)
    return {**summarize(errors, 0).as_dict(), "fallbacks": int(sum(not r[2] for r in rows)),
            "frames": len(rows), "post_processing": "RegistrationConfig() (the default)",
            "seed": HELD_OUT_SEED, "poses": poses.name, "court": "fiba",
            "ms_per_frame_in_process": float(np.mean([r[3] for r in rows])),
            "render_s": rendered_s, "stage_s": time.monotonic() - t0,
            "per_image_cm": [round(float(e), 4) for e in errors]}


# ------------------------------------------------------------------------------ main
def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--new", type=Path, default=Path("/tmp/gpu_run/best.pt"),
                   help="the GPU run's release file (absent: the bundled model only)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--budget-s", type=float, default=165.0)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--throughput-batch", type=int, default=32)
    p.add_argument("--seconds", type=float, default=1.5, help="timed seconds per figure")
    p.add_argument("--no-compile", action="store_true")
    p.add_argument("--holdout-workers", type=int, default=12)
    p.add_argument("--holdout-frames", type=int, default=None, help="the first N poses only")
    p.add_argument("--no-holdout", action="store_true")
    p.add_argument("--models", nargs="+", default=["bundled", "new"], choices=["bundled", "new"])
    return p.parse_args(argv)


def main(argv=None) -> dict:
    global ARGS
    ARGS = args = parse_args(argv)
    dev = torch.device(args.device)
    cuda = dev.type == "cuda"
    if cuda:
        torch.backends.cudnn.benchmark = True
    card = torch.cuda.get_device_name(dev) if cuda else (platform.processor() or
                                                         platform.machine())
    log(f"device {dev} ({card}), torch {torch.__version__}")
    models = {"bundled": weights_path("bundled")} if "bundled" in args.models else {}
    if "new" in args.models and args.new.is_file():
        models["new"] = args.new
    elif "new" in args.models:
        log(f"{args.new}: not found, the bundled model only")
    result = {"benchmark": "GPU network latency / throughput and the hold-out preview",
              "device": card, "torch": torch.__version__,
              "cuda": torch.version.cuda if cuda else None, "models": {}}
    loaded = {}
    for name, path in models.items():
        model, meta = load_checkpoint(path)
        size = tuple(int(s) for s in meta["input_size"])
        loaded[name] = (model.to(dev).eval(), size)
        result["models"][name] = {"weights": str(path), "sha256": file_sha256(path),
                                  "input_size": list(size), "cases": []}
        log(f"{name}: {path} ({size[0]}x{size[1]})")

    def stage(key: str) -> None:
        for name, (model, size) in loaded.items():
            r = (onnx_case(models[name], size, dev, args) if key == "onnx"
                 else torch_case(key, model, size, dev, args))
            result["models"][name]["cases"].append(r)
            log(f"  {name}, {describe(r)}")

    # the cheap figures first, then the hold-out preview, then what takes compiling
    stage("eager")
    stage("bf16")
    if "new" not in models:
        result["holdout"] = {"skipped": f"{args.new} not found"}
    elif args.no_holdout:
        result["holdout"] = {"skipped": "--no-holdout"}
    else:
        result["holdout"] = holdout(models["new"], dev, args)
        h = result["holdout"]
        log("hold-out: " + (h.get("skipped") or f"mean {h['mse_cm']:.1f} cm, median "
                                                 f"{h['median_cm']:.1f}, {h['fallbacks']} "
                                                 f"fallbacks over {h['frames']} frames"))
    stage("compile")
    stage("onnx")
    result["elapsed_s"] = time.monotonic() - START
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "gpu_bench.json", result, indent=1)
    log(f"written to {args.out / 'gpu_bench.json'}")
    return result


ARGS = None

if __name__ == "__main__":
    main()
