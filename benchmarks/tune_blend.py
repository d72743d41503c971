"""Which blend share should `kalicalib adapt` release? Shares judged on the tuning sets.

Each adapted run's unblended weights (``OUT/rounds/K/model.pt``) are blended with the bundled
model at every share (:func:`kalicalib.adapt.finetune.blend_weights`, as ``adapt --blend S``
does), and every frame of the four tuning sets of ``eval_tuning_sets.py`` (training pose
pool, never ``dsr_val.json``) is registered by each blend without its rescue and once by the
bundled model; the product's rescue (``rescue_below``, judged by line alignment) is then
replayed on those registrations (``tune_rescue.py``'s cache and replay).

The rule (docs/ADAPT.md, fixed before any result): a share is eligible for a model when that
model's means on both training-look sets stay within 1.05 × the bundled model's; a share
replaces the default only if it is eligible for every model and its score — the sum over the
models of the two hold-out-look means, each over the bundled model's — is more than 1 % lower.

Usage: python benchmarks/tune_blend.py --tuned NAME=UNBLENDED.pt ... [--shares 0.75 0.9]
       [--work DIR] [--cache DIR] [--out F]
→ prints a table, writes results/tuning_sets_blend_share.json.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from kalicalib.adapt.finetune import FinetuneConfig, blend_weights
from kalicalib.files import write_json
from kalicalib.network.meta import BUNDLED_WEIGHTS
from kalicalib.registration import RegistrationConfig

from eval_tuning_sets import SETS
from tune_rescue import registrations, replay, tuning_arguments, tuning_sets


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tuned", nargs="+", required=True, metavar="NAME=UNBLENDED.pt",
                        help="unblended adapted weights (their start must be the bundled model)")
    parser.add_argument("--shares", type=float, nargs="+", default=[0.75, 0.85, 0.9])
    tuning_arguments(parser, "/tmp/kalicalib-tune-blend", "tuning_sets_blend_share.json")
    args = parser.parse_args()
    tuned = dict(item.split("=", 1) for item in args.tuned)
    work, seeds, hold_out, training = tuning_sets(args.work)
    cache = Path(args.cache)
    rows = {("bundled", s): registrations(None, work / f"seed{s}", cache / f"bundled_{s}.json",
                                          f"bundled {s}") for s in seeds}
    bundled = {s: float(np.mean([r["error_cm"] for r in rows["bundled", s]])) for s in seeds}
    below = RegistrationConfig().rescue_below
    result = {"sets": {n: s for n, (_, _, s) in SETS.items()}, "bundled_mean_cm": bundled,
              "default": FinetuneConfig.blend, "shares": {}}
    for share in args.shares:
        entry = {"models": {}, "eligible": 0, "score": 0.0}
        for model, weights in tuned.items():
            release = cache / f"{model}_S{share}.pt"
            if not release.is_file():
                blend_weights(BUNDLED_WEIGHTS, Path(weights), release, share)
            means, fallbacks = {}, {}
            for s in seeds:
                adapted = registrations(str(release), work / f"seed{s}",
                                        cache / f"{model}_S{share}_{s}.json", f"{model} {share} {s}")
                kept = [replay(a, b, below, "alignment")[0]
                        for a, b in zip(adapted, rows["bundled", s])]
                means[s] = float(np.mean([r["error_cm"] for r in kept]))
                fallbacks[s] = sum(not r["ok"] for r in kept)
            eligible = all(means[s] <= 1.05 * bundled[s] for s in training)
            score = sum(means[s] / bundled[s] for s in hold_out)
            entry["models"][model] = {"mean_cm": means, "fallbacks": fallbacks,
                                      "eligible": eligible, "score": score}
            entry["eligible"] += eligible
            entry["score"] += score
        result["shares"][str(share)] = entry
    default = result["shares"].get(str(FinetuneConfig.blend))
    better = [s for s, e in result["shares"].items() if e["eligible"] == len(tuned)
              and (default is None or e["score"] < 0.99 * default["score"])]
    result["winner"] = min(better, key=lambda s: result["shares"][s]["score"]) if better \
        else str(FinetuneConfig.blend)
    write_json(args.out, result, indent=1)
    print("| share | " + " | ".join(tuned) + " | eligible | score |")
    print("|---|" + "---|" * (len(tuned) + 2))
    for share, e in result["shares"].items():
        cells = [" / ".join(f"{m['mean_cm'][s]:.2f}" for s in seeds) + ("" if m["eligible"]
                                                                          else " ✗")
                 for m in e["models"].values()]
        print(f"| {share} | " + " | ".join(cells) + f" | {e['eligible']} | {e['score']:.3f} |")
    print(f"winner: {result['winner']}")
    return result


if __name__ == "__main__":
    main()
