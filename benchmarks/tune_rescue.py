"""When should an adapted model ask its starting weights? Rescue policies on the tuning sets.

An adapted release names the weights it started from (docs/ADAPT.md, "the rescue"). Each
policy decides which of the adapted registrations the starting weights also register, and
which of the two answers is kept. Every frame of the four tuning sets of
``eval_tuning_sets.py`` (training pose pool, never ``dsr_val.json``) is registered once by
each adapted model without its rescue and once by the bundled model (the start), through
:class:`~kalicalib.registration.Registrar` with the default post-processing; the policies
are then replayed on those cached registrations, exactly as ``Registrar`` combines them.

The rule: a policy is eligible for a model when that model's means on both training-look
sets stay within 1.05 × the bundled model's (fixed before any result) and its mean on the
challenge-like hold-out-look set within 1.05 × the first policy's, asking on fallbacks only
(added after the held-out sets showed that a gain on tight views can hide a loss on
challenge-like ones). Policies are ranked by the number of models they are eligible for,
then by the sum over the models of their two hold-out-look means, each over the bundled
model's (lower wins); within 1 % of the best at equal eligibility, the policy that asks the
starting weights least often wins.

Usage: python benchmarks/tune_rescue.py --adapted NAME=RELEASE.pt ... [--work DIR]
       [--cache DIR] [--out F]
→ prints a table, writes results/tuning_sets_rescue_contest.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from kalicalib.files import write_json
from kalicalib.registration import Registrar

from eval_ood import register_folder
from eval_tuning_sets import POOL, SETS, render_set

REPO = Path(__file__).resolve().parents[1]
FRAMES = 192
# name: (asked when the adapted confidence is below, which answer is kept: "ok" = the
# start's when the adapted weights fell back and it did not; "confidence" / "alignment" =
# the start's when it is ok and the adapted weights fell back or it scores higher)
POLICIES = {
    "fallbacks only (before)": (0.0, "ok"),
    "unsure < 0.2, higher confidence": (0.2, "confidence"),
    "unsure < 0.5, higher confidence": (0.5, "confidence"),
    "every frame, higher confidence": (1.01, "confidence"),
    "unsure < 0.2, higher line alignment": (0.2, "alignment"),
    "unsure < 0.5, higher line alignment": (0.5, "alignment"),
    "unsure < 0.6, higher line alignment (default)": (0.6, "alignment"),
    "unsure < 0.7, higher line alignment": (0.7, "alignment"),
}


def tuning_sets(work_root: str) -> tuple[Path, list[int], list[int], list[int]]:
    """The four sets rendered once under ``work_root`` → (their folder, every seed, the
    hold-out-look seeds, the training-look seeds); exits when the pose pool is missing."""
    if not POOL.is_file():
        sys.exit(f"{POOL}: the training pose pool is not available")
    work = Path(work_root) / str(FRAMES)
    for rezoom, families, seed in SETS.values():
        render_set(work / f"seed{seed}", rezoom, families, seed, FRAMES)
    return (work, [s for _, _, s in SETS.values()],
            [s for _, f, s in SETS.values() if f == "holdout"],
            [s for _, f, s in SETS.values() if f == "train"])


def tuning_arguments(parser: argparse.ArgumentParser, cache: str, out: str) -> None:
    """The options every tuning-set replay takes: the rendered sets, the registration cache
    and the results file (``out`` under benchmarks/results)."""
    parser.add_argument("--work", default="/tmp/kalicalib-tuning-sets")
    parser.add_argument("--cache", default=cache)
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / out))


def registrations(weights: str | None, folder: Path, cache: Path, desc: str) -> list[dict]:
    """Per frame of ``folder``: status, confidence and error of ``weights`` (no rescue)."""
    if cache.is_file():
        return json.loads(cache.read_text())
    registrar = Registrar.from_checkpoint(weights, rescue=False)
    regs, errors, _ = register_folder(folder, registrar, desc)
    rows = [{"ok": r.ok, "confidence": float(r.confidence), "line_alignment": r.line_alignment,
             "error_cm": float(e)} for r, e in zip(regs, errors)]
    write_json(cache, rows)
    return rows


def replay(adapted: dict, start: dict, below: float, keep: str):
    """(the registration kept, whether the start was asked) for one frame, as
    ``Registrar`` combines them."""
    if adapted["ok"] and adapted["confidence"] >= below:
        return adapted, False
    if not start["ok"] or keep == "ok":
        return (start if start["ok"] and not adapted["ok"] else adapted), True
    if not adapted["ok"]:
        return start, True
    a, b = start["line_alignment"], adapted["line_alignment"]
    if keep == "confidence" or a is None or b is None:
        return (start if start["confidence"] > adapted["confidence"] else adapted), True
    return (start if a > b else adapted), True


def winner(policies: dict) -> str:
    """The rule's choice: most models eligible, then the lowest score; within 1 % of that
    score, the policy asking the starting weights least often."""
    most = max(e["eligible"] for e in policies.values())
    best = min(e["score"] for e in policies.values() if e["eligible"] == most)
    close = [name for name, e in policies.items()
             if e["eligible"] == most and e["score"] <= 1.01 * best]
    return min(close, key=lambda name: policies[name]["asked"])


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--adapted", nargs="+", required=True, metavar="NAME=RELEASE",
                        help="adapted releases (their start must be the bundled model)")
    tuning_arguments(parser, "/tmp/kalicalib-tune-rescue", "tuning_sets_rescue_contest.json")
    args = parser.parse_args()
    models = dict(item.split("=", 1) for item in args.adapted)
    work, seeds, hold_out, training = tuning_sets(args.work)
    cache = Path(args.cache)
    rows = {}
    for name, (_, _, seed) in SETS.items():
        for model, weights in {"bundled": None, **models}.items():
            rows[model, seed] = registrations(weights, work / f"seed{seed}",
                                              cache / f"{model}_{seed}.json", f"{name} / {model}")
    bundled = {s: np.mean([r["error_cm"] for r in rows["bundled", s]]) for s in seeds}
    result = {"sets": {n: s for n, (_, _, s) in SETS.items()}, "bundled_mean_cm": bundled,
              "policies": {}}
    first, reference = next(iter(POLICIES)), {}
    for policy, settings in POLICIES.items():
        entry = {"models": {}, "eligible": 0, "score": 0.0, "asked": 0, "frames": 0}
        for model in models:
            means = {}
            for s in seeds:
                kept = [replay(a, b, *settings) for a, b in zip(rows[model, s], rows["bundled", s])]
                means[s] = float(np.mean([r["error_cm"] for r, _ in kept]))
                entry["asked"] += sum(asked for _, asked in kept)
                entry["frames"] += len(kept)
            if policy == first:
                reference[model] = means[hold_out[0]]
            eligible = (all(means[s] <= 1.05 * bundled[s] for s in training)
                        and means[hold_out[0]] <= 1.05 * reference[model])
            entry["eligible"] += eligible
            entry["score"] += sum(means[s] / bundled[s] for s in hold_out)
            entry["models"][model] = {"mean_cm": means, "eligible": eligible}
        result["policies"][policy] = entry
    result["winner"] = winner(result["policies"])
    write_json(args.out, result, indent=1)
    print("| policy | " + " | ".join(models) + " | eligible | score | asked |")
    print("|---|" + "---|" * (len(models) + 3))
    for policy, e in result["policies"].items():
        cells = [" / ".join(f"{m['mean_cm'][s]:.2f}" for s in seeds) + ("" if m["eligible"] else " ✗")
                 for m in e["models"].values()]
        print(f"| {policy} | " + " | ".join(cells) + f" | {e['eligible']} | {e['score']:.3f} | "
              f"{100 * e['asked'] / e['frames']:.0f} % |")
    print(f"winner by the rule: {result['winner']}")
    return result


if __name__ == "__main__":
    main()
