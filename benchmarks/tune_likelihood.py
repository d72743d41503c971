"""The likelihood chooser's decisions, made on tuning sets and never on the held-out poses.

Tuning sets (frames of the *training* pose pool ``dsr_val_2022-04.json``, flipped at random
and re-zoomed; the held-out ``dsr_val.json`` is never read), rendered by
``eval_tuning_sets.py``'s code with its seeds:

- ``pool 0.8–1.25, hold-out looks`` (seed 101) and ``pool 1.4–2.2, hold-out looks`` (seed
  102): appearance families training never draws, at challenge-like and tight zooms;
- ``pool 0.8–1.25, training looks`` (seed 103): the training families.

``cache`` runs the networks once per frame (the product's runtime: int8 on a CPU) and stores
their softmax heatmaps (float16) —
each expert's reading of the image and the bundled model's reading of the mirrored image —
so that post-processing variants are compared on the same network outputs.
``evaluate`` registers every cached frame under each named post-processing variant and
prints the official metric (mean, median, frames beyond 1 m).

Each decision's rule, written before its results, and its verdict are in
``tune_likelihood_rules.md`` beside this script.

Sets rendered as the held-out sets are (``--lens``: the pool's poses through ``kalicalib
render``, lens distortion on half the frames; ``--sampled``: poses of the sampler no network
has seen) are reported for today and the default, with no decision taken on them
(``held_out_like_sets`` in the results file).

Usage: python benchmarks/tune_likelihood.py cache [--frames 96] [--experts bundled V1.pt]
           [--harsh] [--lens] [--sampled]
       python benchmarks/tune_likelihood.py evaluate [--variants A B ...] [--pooled A ...]
           [--harsh] [--lens] [--sampled] [--out benchmarks/results/tune_likelihood.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

from kalicalib.challenge import read_ground_truth_P  # noqa: E402
from kalicalib.files import read_image, write_json  # noqa: E402
from kalicalib.metric import per_image_errors_cm  # noqa: E402
from kalicalib.registration import Registrar  # noqa: E402
from kalicalib.registration.keypoints import softmax  # noqa: E402
from kalicalib.registration.search import SearchConfig  # noqa: E402

import eval_ood  # noqa: E402
import eval_tuning_sets  # noqa: E402

# name: (how it is rendered, appearance families, seed). Rendered: a (lo, hi) re-zoom of
# the pool's flipped poses; None, the pool's poses as the held-out sets are (LENS);
# "sampled", poses of the sampler (SAMPLED)
SETS = {
    "pool 0.8–1.25, hold-out looks": ((0.8, 1.25), "holdout", 101),
    "pool 1.4–2.2, hold-out looks": ((1.4, 2.2), "holdout", 102),
    "pool 0.8–1.25, training looks": ((0.8, 1.25), "train", 103),
}
HARSH = {"pool 0.8–1.25, harsh looks": ((0.8, 1.25), "harsh", 104)}  # with --harsh
# with --lens: rendered as the held-out sets are (``kalicalib render --poses``: no flip, no
# re-zoom, lens distortion on half the frames), on the training pool's poses, other seeds
LENS = {"pool as held out, hold-out looks, lens": (None, "holdout", 105),
        "pool as held out, harsh looks, lens": (None, "harsh", 106)}
# with --sampled: poses no network has seen (``kalicalib render --random``: the pose
# sampler's ranges, lens distortion on half the frames), as the held-out poses are unseen
SAMPLED = {"sampled poses, hold-out looks, lens": ("sampled", "holdout", 107),
           "sampled poses, harsh looks, lens": ("sampled", "harsh", 108)}


def cache(work: Path, frames: int, experts: list[str], backend: str = "auto",
          sets: dict = SETS) -> None:
    """``backend``: the networks' runtime (default: the product's, in int8 on a CPU
    whatever this CPU's int8 speed, as the recorded figures were)."""
    precision = "int8" if backend == "auto" else None
    registrars = [Registrar.from_checkpoint(None if e == "bundled" else e, backend=backend,
                                            precision=precision) for e in experts]
    for name, (rezoom, families, seed) in sets.items():
        folder = work / f"seed{seed}"
        if rezoom == "sampled":
            eval_ood.render(folder, families, seed, random_frames=frames)
        elif rezoom is None:
            eval_ood.render(folder, families, seed, poses=eval_tuning_sets.POOL)
        else:
            eval_tuning_sets.render_set(folder, rezoom, families, seed, frames)
        out = folder / "probs"
        out.mkdir(exist_ok=True)
        for i in tqdm(range(frames), desc=name, unit="img"):
            target = out / f"{i}.npz"
            if target.is_file():
                continue
            image = read_image(folder / "images" / f"{i}.png")
            readings = {}
            for e, reg in enumerate(registrars):
                lg = np.asarray(reg.network(reg.preprocess([image])))[0]
                readings[f"expert{e}"] = softmax(lg, axis=0).astype(np.float16)
            readings["mirror0"] = registrars[0]._mirrored_probs([image])[0].astype(np.float16)
            tmp = out / f".{i}.tmp.npz"
            np.savez(tmp, **readings)
            tmp.rename(target)


class CachedReadings:
    """A registrar's network that returns a cached frame's readings: ``log p`` as logits
    (their softmax is ``p``), the mirrored reading through ``mirrored``."""

    def __init__(self, readings: dict, key: str):
        self.readings, self.key = readings, key

    def __call__(self, batch):
        return np.log(np.maximum(self.readings[self.key].astype(np.float32), 1e-30))[None]


def registrar_for(readings: dict, config, experts: int, base: Registrar) -> Registrar:
    """A registrar over one cached frame: the bundled model's reading (and mirror), plus
    ``experts`` − 1 more networks' readings pooled with it."""
    reg = Registrar(CachedReadings(readings, "expert0"), base.grid, base.input_size, config,
                    base.fallback_camera)
    reg._mirrored_probs = lambda images: [readings["mirror0"].astype(np.float32)]
    reg.experts = [Registrar(CachedReadings(readings, f"expert{e}"), base.grid,
                             base.input_size, config, base.fallback_camera)
                   for e in range(1, experts)]
    return reg


VARIANTS = {  # name: (RegistrationConfig changes, networks pooled)
    "today": (dict(search=SearchConfig(enabled=False)), 1),
    "a1": (dict(search=SearchConfig(switch_ratio=1.0)), 1),
    "default": (dict(), 1),  # the shipped settings
    "a1.2": (dict(search=SearchConfig(switch_ratio=1.2)), 1),
    "a1.5": (dict(search=SearchConfig(switch_ratio=1.5)), 1),
    "a2": (dict(search=SearchConfig(switch_ratio=2.0)), 1),
    "a1 l500": (dict(search=SearchConfig(switch_ratio=1.0, line_weight=500.0)), 1),
    "a1.5 l500": (dict(search=SearchConfig(switch_ratio=1.5, line_weight=500.0)), 1),
    "keep0": (dict(search=SearchConfig(keep_within_cm=0.0)), 1),
    "keep25": (dict(search=SearchConfig(keep_within_cm=25.0)), 1),
    "eval10": (dict(search=SearchConfig(max_evaluations=10)), 1),
    "starts3": (dict(search=SearchConfig(starts=3)), 1),
    "lean": (dict(search=SearchConfig(starts=2, max_evaluations=10)), 1),
    "share0.85": (dict(search=SearchConfig(start_share=0.85)), 1),
    "share1": (dict(search=SearchConfig(start_share=1.0)), 1),
    "climb4": (dict(search=SearchConfig(climb_sigmas_hm=(4.0, 2.0))), 1),
    "prefilter4096": (dict(search=SearchConfig(prefilter=4096)), 1),
    "scan_all": (dict(search=SearchConfig(prefilter=0)), 1),
    "wide": (dict(search=SearchConfig(climb_sigmas_hm=(4.0, 2.0), prefilter=4096)), 1),
    # the neighbour rule's variant, now the default; "before near" is the default without it
    "near": (dict(search=SearchConfig(neighbour_shifts_cm=(150.0, 300.0),
                                      neighbour_zooms=(0.85, 1.0, 1.18))), 1),
    "before near": (dict(search=SearchConfig(neighbour_shifts_cm=())), 1),
    "near wide": (dict(search=SearchConfig(neighbour_shifts_cm=(150.0, 300.0, 450.0),
                                           neighbour_zooms=(0.72, 0.85, 1.0, 1.18, 1.4))), 1),
    "near 3": (dict(search=SearchConfig(starts=3)), 1),
    "near fine": (dict(search=SearchConfig(neighbour_shifts_cm=(75.0, 150.0, 300.0))), 1),
    "share0.5": (dict(search=SearchConfig(start_share=0.5)), 1),  # now the default
    "share0.7": (dict(search=SearchConfig(start_share=0.7)), 1),  # the default before it
    "shortlist128": (dict(search=SearchConfig(shortlist=128)), 1),
    "one threshold": (dict(voting_thresholds_px=(35.0,)), 1),  # passed, not adopted (test a)
    "two thresholds": (dict(voting_thresholds_px=(35.0, 15.0)), 1),  # the default
    "so0.1": (dict(second_opinion_below=0.1), 1),
    "so0": (dict(second_opinion_below=0.0), 1),
}


def evaluate(work: Path, variants: list[str], frames: int, out: Path | None,
             pooled: list[str] = (), sets: dict = SETS) -> dict:
    """Every variant of ``variants`` (and those of ``pooled`` with the first model's
    reading pooled) on every tuning set → the per-set figures and, per variant, the sum of
    the two hold-out-look means the rules compare."""
    base = Registrar.from_checkpoint(None, backend="torch")
    result = {}
    runs = [(name, False) for name in variants] + [(name, True) for name in pooled]
    for name, with_first in runs:
        changes, experts = VARIANTS[name]
        if with_first:
            experts, name = 2, f"{name} + first model"
        config = dataclasses.replace(base.config, **changes)
        result[name] = {}
        for set_name, (_, _, seed) in sets.items():
            folder = work / f"seed{seed}"
            size, gt = read_ground_truth_P(folder / "ground_truth.json")
            Ps, cpu_ms, switched, kept, asked = [], [], 0, [], 0
            for i in tqdm(range(min(frames, len(gt))), desc=f"{name} / {set_name}",
                          leave=False):
                cached = folder / "probs" / f"{i}.npz"
                if not cached.is_file():
                    continue
                with np.load(cached) as f:
                    readings = dict(f)
                image = read_image(folder / "images" / f"{i}.png")
                t = time.process_time()
                reg = registrar_for(readings, config, experts, base).register(image)
                cpu_ms.append(1e3 * (time.process_time() - t))
                switched += bool(reg.choice and reg.choice.get("switched"))
                asked += bool(reg.second_opinion)
                Ps.append(reg.camera.P)
                kept.append(i)
            e = per_image_errors_cm(np.stack(Ps), gt[kept], *size)
            result[name][set_name] = {
                "frames": len(e), "mean_cm": float(e.mean()), "median_cm": float(np.median(e)),
                "over_1m": int((e > 100).sum()), "switched": switched,
                "second_opinions": asked,
                "cpu_ms_per_frame": float(np.mean(cpu_ms)),
                "per_image_cm": [round(float(x), 3) for x in e]}
            print(f"| {name} | {set_name} | {e.mean():.1f} | {np.median(e):.2f} | "
                  f"{(e > 100).sum()} | {switched} | {np.mean(cpu_ms):.0f} |", flush=True)
    if out is not None and out.is_file():  # earlier variants stay; those rerun are replaced
        result = {**json.loads(out.read_text())["variants"], **result}
    summary = summarise(result, frames)
    if out is not None:
        write_json(out, summary, indent=1)
    return summary


def summarise(variants: dict, frames: int) -> dict:
    """The results file: every variant's figures and the sums the rules compare."""
    looks = [name for name, (_, families, _) in SETS.items() if families == "holdout"]
    return {"frames_per_set": frames, "rule": "benchmarks/tune_likelihood_rules.md",
            "variants": variants,
            "hold_out_look_mean_sums_cm": {v: round(sum(r[s]["mean_cm"] for s in looks), 2)
                                           for v, r in variants.items()
                                           if all(s in r for s in looks)}}


def _set_options(parser) -> None:
    parser.add_argument("--harsh", action="store_true", help="the harsh-looks set too")
    parser.add_argument("--lens", action="store_true", help="the sets rendered as held out too")
    parser.add_argument("--sampled", action="store_true", help="the sets of sampled poses too")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("cache")
    c.add_argument("--frames", type=int, default=96)
    c.add_argument("--experts", nargs="+", default=["bundled"])
    c.add_argument("--backend", default="auto", choices=["auto", "torch", "onnx"])
    c.add_argument("--work", type=Path, default=Path("/tmp/kalicalib-tune-likelihood"))
    _set_options(c)
    v = sub.add_parser("evaluate")
    v.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    v.add_argument("--frames", type=int, default=96)
    v.add_argument("--pooled", nargs="*", default=[], choices=list(VARIANTS),
                   help="these variants also with the first model's reading pooled")
    v.add_argument("--work", type=Path, default=Path("/tmp/kalicalib-tune-likelihood"))
    v.add_argument("--out", type=Path, default=None,
                   help="results file; variants already in it and not rerun are kept")
    _set_options(v)
    args = parser.parse_args()
    sets = {**SETS, **(HARSH if args.harsh else {}), **(LENS if args.lens else {}),
            **(SAMPLED if args.sampled else {})}
    if args.command == "cache":
        cache(args.work, args.frames, args.experts, args.backend, sets)
    else:
        evaluate(args.work, args.variants, args.frames, args.out, args.pooled, sets)


if __name__ == "__main__":
    main()
