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

The decision rule, written before any result: among the variants of ``VARIANTS`` (today's
voting alone; the chooser with ``switch_ratio`` 1, 1.2, 1.5, 2 and ``line_weight`` 0; 1 and
1.5 with ``line_weight`` 500), the default is the one with the lowest sum of the means of
the two hold-out-look sets, provided the training-looks set's mean is not above today's by
more than 2 % and no set has more frames beyond 1 m than today; variants within 1 % of the
best sum: the one nearest voting (the highest ``switch_ratio``, then the lowest
``line_weight``). The first model ships beside the bundled one as a second expert when the
chosen variant with both networks pooled (``--pooled default``) has a lower sum than without, by the
same constraints.

The cost rules, each written before its results and judged against the default of its
time (same terms: the sum at most 1 % above the default's, the training-looks mean at most
2 % above, no set with more frames beyond 1 m): ``keep10`` / ``keep25`` (voting's line-refined
choice stands against a hypothesis within 10 / 25 cm of it) replace the default, the larger
first; then the speed variants, the cheapest first: ``eval10`` (10 residual evaluations per
climb stage, not 15), ``starts3`` / ``lean`` (3 starts / 2 starts and 10 evaluations, against
the 2 starts chosen), ``share0.85`` and ``share1`` (a start must score 0.85 or 1 × the best
known hypothesis on the scan's maps, not 0.7). Chosen: keep10 and 2 starts.

The coverage rule, written before its results: on the tuning sets' frames beyond 1 m the
dictionary's nearest entries lie 1.5–3 m from the truth and the first look drops some of the
best-scanned ones. ``climb4`` (a first climb on the scan's 4-cell maps before the 2-cell
one), ``prefilter4096`` (the first look keeps 4 096 entries, not 1 024), ``scan_all`` (no
first look) and ``wide`` (``climb4`` and ``prefilter4096``) replace the default when their sum
is at least 2 % below the default's (what they cost must buy something), on the same
constraints; of those that pass, the lowest sum, within 1 % of it the cheapest.

The neighbour rule, written before its results: ``near`` (each start is replaced by the best,
on the scan's soft maps, of itself and its neighbours: its floor shifted by 0, ±1.5 and ±3 m
along each court axis and zoomed by 0.85, 1 and 1.18 about the image centre, 74 neighbours a
start) replaces the default on the coverage rule's terms (the sum at least 2 % below the
default's, the training-looks mean at most 2 % above, no set with more frames beyond 1 m).
Both are run on the same cached heatmaps, the default again beside it (heatmaps cached on
another CPU may differ in the last bits of int8).

The wider-neighbour rule, written before its results, after ``near`` became the default:
``near wide`` (shifts 0, ±1.5, ±3, ±4.5 m; zooms 0.72, 0.85, 1, 1.18, 1.4: 244 neighbours)
and ``near 3`` (``near`` with 3 starts) replace the default on the same terms against it
(the sum at least 2 % below, the training-looks mean at most 2 % above, no set with more
frames beyond 1 m); of those that pass, the lowest sum, within 1 % of it the cheaper
(``near wide``). Neither passed.

The voting-neighbour rule, written before its results: ``near voting`` (voting's hypothesis
that scores best on the scan's maps is moved to the best of its neighbours too and, when that
moves it beyond ``distinct_cm``, climbed as one more start) replaces the default on the same
terms against it (the sum at least 2 % below, the training-looks mean at most 2 % above, no
set with more frames beyond 1 m). It did not pass: its figures were ``near``'s on every set
(39.23), and it is not an option of the product.

The harsh rule, written before its results: ``--harsh`` adds a fourth set, ``pool 0.8–1.25,
harsh looks`` (seed 104: the held-out families beyond the training ranges, as the harsh
held-out set draws them, on poses of the training pool). With the neighbour look on, the
switch ratio is chosen again among 1 (the default), 1.2 and 1.5 (``a1.2``, ``a1.5``): a
ratio replaces 1 when the mean, over the three sets of unseen looks (two hold-out looks,
harsh), of its mean relative to the default's is at most 0.98, the training-looks mean is at
most 2 % above the default's, and no set has more frames beyond 1 m; of those that pass,
the lowest relative mean, within 1 % of it the higher ratio. Neither passed (1.03 both).

The finer-neighbour rule, written before its results: on the tuning sets' frames beyond 1 m,
climbs started 50 cm from the truth end 13–82 cm from it on half of them, farther on the
rest, so a start needs to land within about a metre. ``near fine`` (shifts 0, ±0.75, ±1.5,
±3 m; zooms 0.85, 1, 1.18: 146 neighbours) replaces the default on the neighbour rule's terms
against it (the sum at least 2 % below, the training-looks mean at most 2 % above, no set
with more frames beyond 1 m). It did not pass (39.24 against 39.23).

The reach rule, written before its results: ``share0.5`` (a start needs 0.5 × the best known
hypothesis's scan score, not 0.7: the search runs on more frames) and ``shortlist128`` (the
distinct starts are taken from the best 128 scanned entries, not 64) replace the default on
the neighbour rule's terms against it (the sum at least 2 % below, the training-looks mean
at most 2 % above, no set with more frames beyond 1 m); of those that pass, the lowest sum,
within 1 % of it ``shortlist128`` (it costs less). ``share0.5`` passed (38.24 against 39.23)
and is the default; ``shortlist128`` gave the default's figures.

The voting-cost rule, written before its results (#42's post-processing budget): ``one
threshold`` (voting fits each point set at 35 px only, not at 35 and then 15 px) replaces the
default when, on the four sets (``--harsh``), the sum of the two hold-out-look means is at
most 1 % above the default's, the training-looks and harsh-looks means at most 2 % above
theirs, and no set has more frames beyond 1 m. It passed (37.38 against 38.24 cm) but is not
the default: the likelihood's acceptance test (a) — oracle heatmaps with a strong false peak
on 30 % of the channels, the true camera within 2 cm — then fails (4.2 cm), since without
the 15 px refit a false peak within 35 px of its true place stays in the fit.

The second-opinion rule, written before its results: ``second_opinion_below`` (0.2) was
chosen before the search, whose margin now lowers the confidence, so the mirrored image is
registered on more frames (a network pass each). ``so0.1`` and ``so0`` (0.1; 0: never)
replace 0.2 when, on all eight sets (``--harsh --lens --sampled``), the sum of the means of
the seven sets of unseen looks or poses (all but training looks) is at most 1 % above the
default's, the training-looks mean at most 2 % above, and no set has more frames beyond
1 m; of those that pass, the lower threshold (it saves the mirrored pass on more frames).
Neither passed: 0.1 summed 144.9 cm against 142.8 with one more frame beyond 1 m, 0 174.7; 0.2
asks on 218 of the 768 frames.

The slope rule, written before its results (the search's cost, #36: at most 30 ms a frame):
the climbs read each keypoint's slope as the difference of the map's bilinear reads half a
cell to either side (four more lookups a keypoint) instead of from slope maps built per frame
and blur (a (3 K h, w) stack, about 3 ms a frame). That replaces the slope maps when, on the
eight sets, the sum of the seven unseen sets' means is at most 1 % above the default's, the
training-looks mean at most 2 % above, no set has more frames beyond 1 m, and the tests of
the likelihood pass. It did not pass: the unseen sum fell (138.9 against 142.8 cm) but the
harsh-looks set had a fifth frame beyond 1 m and the training-looks mean rose 2.2 %; it saved
about 2.4 ms a frame.

The opinion rule, written before its results: a second opinion keeps the most confident of
the first registration and its alternatives (the mirrored reading, the mean of readings,
the looser RANSAC), but the search's margin makes every confidence small and alike. ``by
likelihood`` keeps instead, of those that are not fallbacks, the one whose camera the
pooled likelihood of both readings (the first and the mirrored, and any experts) scores
highest: the mirrored reading becomes one more source of hypotheses judged by the same
score. It replaces the confidence when, on the eight sets, the sum of the seven unseen
sets' means is at most 0.98 × the default's (a new rule must buy something), the
training-looks mean at most 2 % above, and no set has more frames beyond 1 m. It did not
pass (144.4 against 142.8 cm, 1.01 ×), though the frames beyond 1 m fell 23 → 20 over the
eight sets; the option was removed (``opinions`` in the results file).

The search-cost rule, written before its results: with the neighbour look and a start share
of 0.5 the search costs more than the 30 ms a frame #36 allows (about 59 ms on the AVX2-only
CPU, against 46 before the share of 0.5). ``eval10`` (10 residual evaluations per climb stage,
not 15) and ``share0.7`` (a start needs 0.7 of the best known scan score) replace the default
when, on the eight sets, the sum of the seven unseen sets' means is at most 1 % above the
default's, the training-looks mean at most 2 % above, and no set has more frames beyond 1 m;
of those that pass, the one with the lower CPU time per frame; both, when both pass and
together they pass too. Neither passed: 153.3 and 148.6 cm against 142.8, each with one
more frame beyond 1 m on a set.

The gate rule, written before its results: the search's climbs run on nearly every frame,
also where voting's hypothesis already explains the heatmaps. ``gate0.8`` and ``gate0.9``
(the search returns no start when one of voting's hypotheses scores, on the scan's soft
maps, at least 0.8 / 0.9 of the most its in-view scan keypoints could score — each channel's
peak) replace the default when, on the eight sets, the sum of the seven unseen sets' means
is at most 1 % above the default's, the training-looks mean at most 2 % above, and no set
has more frames beyond 1 m; of those that pass, the one with the lower CPU time per frame.
Neither passed (156.0 and 151.4 cm against 142.8, one more frame beyond 1 m each); on
25 frames of sampled poses probed before the run the share lay within 0.89–0.96, a narrow
range to gate on; the option was removed.

The compiled-climb rule, written before its results (the search's cost, #36: at most 30 ms a
frame): a climb's residuals and Jacobian come from one compiled kernel (numba) that reads each
keypoint's map value bilinearly in exact arithmetic and its slopes from the map's central
differences at the four cells around it, instead of ``cv2.remap`` reads (positions rounded to
1/32 of a cell) of a slope stack built per frame and blur. The same quantities, not the same
bits; it replaces the numpy evaluation when, on the eight sets, the sum of the seven unseen
sets' means is at most 1 % above the default's, the training-looks mean at most 2 % above, no
set has more frames beyond 1 m, and the tests of the likelihood and the search pass. It
passed and is the default: 141.7 cm against 142.8, training looks 15.17 against 15.20, one
frame fewer beyond 1 m on two sets, none more (``compiled_climb`` in the results file).

The compiled-ridge rule, written before its results (the line refinement is the largest
share of voting's and the chooser's cost, #36 and #42): the ridge search's responses along
the line normals come from one compiled kernel reading the image's channels bilinearly in
exact arithmetic, instead of ``cv2.remap`` reads (positions rounded to 1/32 px) and numpy
passes over them. It replaces them when, on the eight sets, the default's sum of the seven
unseen sets' means is at most 1 % above the compiled climbs' (141.73 cm), its training-looks
mean at most 2 % above, no set has more frames beyond 1 m, the same holds for ``today``
(``--no-search``) against today's figures with the remap, rerun beside it, and the tests pass.
It passed and is the default: 141.9 cm against 141.7, training looks 15.17 as before, today
197.9 against 197.9, frames beyond 1 m unchanged on every set (``compiled_ridges``).

The compiled-lookup rule, written before its results (the search's cost, #36): every other
read of the likelihood maps — the dictionary scan, the neighbour look, the chooser's scores —
by one compiled kernel in exact bilinear arithmetic, as the climbs read them, instead of
``cv2.remap`` (positions rounded to 1/32 of a cell). It replaces the remap when, on the eight
sets, the default's sum of the seven unseen sets' means is at most 1 % above the compiled
ridges' (141.92 cm), its training-looks mean at most 2 % above (15.17 cm), no set has more
frames beyond 1 m, and the tests pass. It passed and is the default: the same figures, no
frame's error moved by more than 0.1 mm (``compiled_lookups``).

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
    return {"frames_per_set": frames, "rule": "the module docstring of "
            "benchmarks/tune_likelihood.py", "variants": variants,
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
