"""The likelihood's costs on ONE CPU core: building the maps of one frame, scoring 10 000
homographies in one call (target ≤ 10 ms), and scanning the camera dictionary.

Heatmaps are the disk targets of sampled cameras (the cost does not depend on what they
show). CPU time of this process (``time.process_time``), so other load on the machine
inflates the figures less than wall time would; best of ``--repeat`` runs.

Usage: python benchmarks/bench_likelihood.py [--repeat 5]
→ prints the figures, writes results/likelihood.json.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np

from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.files import write_json
from kalicalib.registration.dictionary import load_dictionary
from kalicalib.registration.likelihood import LikelihoodMaps
from kalicalib.registration.search import SearchConfig, prepared_for
from kalicalib.synthetic.poses import PoseSampler

INPUT = (480, 272)
SIZE = (960, 540)


def best_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.process_time()
        fn()
        times.append(1e3 * (time.process_time() - start))
    return float(min(times))


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    camera = PoseSampler(1).view(0).camera
    t = frame_targets(camera.resized(INPUT), PAPER_GRID, INPUT)["target"]
    probs = (0.9 * t + 0.1 / len(t)).astype(np.float32)
    maps = LikelihoodMaps.from_probs(probs, PAPER_GRID.n_keypoints)
    dictionary = load_dictionary(PAPER_GRID)
    H = dictionary.homographies_px(SIZE, np.arange(10_000))
    soft = maps.soft(SearchConfig().scan_sigma_hm)
    prepared = prepared_for(PAPER_GRID, soft)
    result = {
        "threads": 1, "repeat": args.repeat, "load_average": list(os.getloadavg()),
        "maps_ms": best_ms(lambda: LikelihoodMaps.from_probs(probs, PAPER_GRID.n_keypoints),
                           args.repeat),
        "score_10000_homographies_ms": best_ms(
            lambda: maps.score_homographies(H, PAPER_GRID, SIZE), args.repeat),
        "score_10000_target_ms": 10.0,
        "soft_maps_ms": best_ms(lambda: LikelihoodMaps.from_probs(
            probs, PAPER_GRID.n_keypoints).soft(SearchConfig().scan_sigma_hm), args.repeat),
        "dictionary_entries": len(dictionary),
        "dictionary_scan_ms": best_ms(lambda: prepared.scores(soft), args.repeat),
    }
    for key, value in result.items():
        print(f"{key:32s} {value}")
    write_json(Path(__file__).resolve().parent / "results" / "likelihood.json", result,
               indent=2)
    return result


if __name__ == "__main__":
    main()
