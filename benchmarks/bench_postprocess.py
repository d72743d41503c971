"""Post-processing time per 960×540 frame on ONE CPU core, beside the network's: decoding,
hypothesis voting and line refinement, on frames of the held-out appearance families.

The network runs once per frame (its time is reported apart); each post-processing
configuration then registers the same cached heatmaps with the image, all configurations on
one frame before the next (the machine's speed drifts within minutes; this way every row
sees the same drift). Targets: voting + refinement ≤ 40 ms per frame; the full camera (principal point from the backboards, k1
from the lines: :mod:`kalicalib.registration.calibrate`) ≤ 5 ms more; the likelihood search
and chooser (:mod:`kalicalib.registration.choose`) ≤ 30 ms more. Last, the second
opinion (the mirrored image's network pass and post-processing, on the frames the default
leaves unsure) averaged over all frames.

``--poses F`` registers the challenge views of a pose file instead (e.g.
``../shared/data/poses/dsr_val.json``: frames rendered from the real poses, 960×540, so the
principal point is free and the backboard scan runs wherever a backboard is in view) and also
reports the camera stage on the views with a rim in view apart.

Usage: python benchmarks/bench_postprocess.py [--frames 40] [--seed 20] [--poses F]
→ prints the figures, writes results/postprocess.json (postprocess_poses.json with --poses).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from kalicalib.challenge import read_ground_truth
from kalicalib.registration import Registrar, RegistrationConfig, register_heatmaps
from kalicalib.registration.calibrate import CameraConfig
from kalicalib.registration.int8_speed import cpu_fingerprint
from kalicalib.registration.keypoints import softmax
from kalicalib.registration.lens import LensConfig
from kalicalib.registration.search import SearchConfig
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer

from eval_camera import in_view  # beside this script: the same test of what a view shows

NO_SEARCH = SearchConfig(enabled=False)
CONFIGS = {
    "keypoints only (one RANSAC pass)": RegistrationConfig(voting=False, refine_lines=False,
                                                           search=NO_SEARCH),
    "refine": RegistrationConfig(voting=False, refine_lines=True, search=NO_SEARCH),
    "vote": RegistrationConfig(voting=True, refine_lines=False, search=NO_SEARCH),
    "vote + refine, floor-exact camera": RegistrationConfig(
        voting=True, refine_lines=True, lens=LensConfig(enabled=False),
        camera=CameraConfig(principal_point="free", backboards=False), search=NO_SEARCH),
    "vote + refine + full camera (--no-search)": RegistrationConfig(search=NO_SEARCH),
    "+ likelihood search and chooser (default)": RegistrationConfig(),
}
DEFAULT, BEFORE = "+ likelihood search and chooser (default)", \
    "vote + refine + full camera (--no-search)"


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seed", type=int, default=20)
    parser.add_argument("--poses", type=Path, default=None,
                        help="render the challenge views of this pose file instead")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    registrar = Registrar.from_checkpoint()
    renderer = SyntheticRenderer(seed=args.seed, appearance=AppearanceConfig(families="holdout"))
    if args.poses is not None:
        if not args.poses.is_file():
            sys.exit(f"{args.poses}: the poses are not available")
        cameras = read_ground_truth(args.poses)[1][:args.frames]
        images = [renderer.render_camera(camera, i).image for i, camera in enumerate(cameras)]
        rims_cm = registrar.grid.points_cm[list(registrar.grid.rim_indices)]
        with_rim = [bool(in_view(camera, rims_cm).any()) for camera in cameras]
    else:
        images, with_rim = [renderer.frame(i).image for i in range(args.frames)], None
    items, network_ms = [], []
    for image in images:
        start = time.perf_counter()
        logits = registrar.network(registrar.preprocess([image]))[0]
        network_ms.append(1e3 * (time.perf_counter() - start))
        items.append((image, softmax(logits, axis=0)))
    result = {"cpu": cpu_fingerprint()[0], "frames": len(items), "threads": 1,
              "size": list(items[0][0].shape[1::-1]),
              "poses": None if args.poses is None else args.poses.name,
              "network_ms": float(np.mean(network_ms)), "load_average": list(os.getloadavg()),
              "post_ms": {}}
    # one-time costs (loading the dictionary and the compiled climbs) are paid before timing
    for name, config in CONFIGS.items():
        register_heatmaps(items[0][1], registrar.grid, config=config, image_bgr=items[0][0],
                          fallback_camera=registrar.fallback_camera)
    # every configuration on a frame before the next frame: the machine's speed drifts by
    # more than the differences between rows within minutes, and this way they share it
    times = {name: [] for name in CONFIGS}
    stages = {name: {} for name in CONFIGS}
    calibrate_ms = {name: [] for name in CONFIGS}  # frame by frame
    for image, probs in items:
        for name, config in CONFIGS.items():
            start = time.perf_counter()
            reg = register_heatmaps(probs, registrar.grid, config=config, image_bgr=image,
                                    fallback_camera=registrar.fallback_camera)
            times[name].append(1e3 * (time.perf_counter() - start))
            for key, value in reg.timings_ms.items():
                stages[name].setdefault(key, []).append(value)
            calibrate_ms[name].append(reg.timings_ms.get("calibrate", 0.0))  # 0: a fallback
    for name in CONFIGS:
        result["post_ms"][name] = {
            "mean": float(np.mean(times[name])), "p90": float(np.percentile(times[name], 90)),
            "stages": {k: float(np.mean(v)) for k, v in stages[name].items()}}
        print(f"{name:34s} {np.mean(times[name]):6.1f} ms "
              f"(p90 {np.percentile(times[name], 90):5.1f})")
    print(f"{'network (480×272 input)':34s} {result['network_ms']:6.1f} ms")
    post = result["post_ms"]
    result["full_camera_added_ms"] = (post[BEFORE]["mean"]
                                      - post["vote + refine, floor-exact camera"]["mean"])
    # the camera stage's own timer, the same frames: a steadier figure than the rows' difference
    result["full_camera_stage_added_ms"] = (
        post[BEFORE]["stages"]["calibrate"]
        - post["vote + refine, floor-exact camera"]["stages"]["calibrate"])
    result["search_added_ms"] = post[DEFAULT]["mean"] - post[BEFORE]["mean"]
    print(f"{'added by the likelihood search':34s} {result['search_added_ms']:6.1f} ms")
    print(f"{'added by the full camera':34s} {result['full_camera_added_ms']:6.1f} ms "
          f"(its stage alone: {result['full_camera_stage_added_ms']:.1f} ms)")
    if with_rim is not None:  # the backboard scan runs on these: the stage on them apart
        rim = np.array(with_rim)
        added = (np.array(calibrate_ms[BEFORE])
                 - np.array(calibrate_ms["vote + refine, floor-exact camera"]))
        result["full_camera_stage_added_ms_by_view"] = {
            "rim in view": {"views": int(rim.sum()), "mean": float(np.mean(added[rim]))},
            "no rim in view": {"views": int((~rim).sum()), "mean": float(np.mean(added[~rim]))}}
        for key, row in result["full_camera_stage_added_ms_by_view"].items():
            print(f"{'  its stage, ' + key:34s} {row['mean']:6.1f} ms ({row['views']} views)")
    # the second opinion: the mirrored image through network and post-processing, on the
    # frames the default leaves unsure; its cost averaged over every frame
    asked, second_ms = 0, 0.0
    for image, probs in items:
        reg = register_heatmaps(probs, registrar.grid, image_bgr=image,
                                fallback_camera=registrar.fallback_camera)
        if registrar._unsure(reg):
            start = time.perf_counter()
            registrar._register(registrar._mirrored_probs([image])[0], image)
            second_ms += 1e3 * (time.perf_counter() - start)
            asked += 1
    result["second_opinion"] = {"asked": asked, "of": len(items),
                                "added_ms_per_frame": second_ms / len(items)}
    print(f"{'second opinion, per frame':34s} {second_ms / len(items):6.1f} ms "
          f"(asked on {asked} of {len(items)})")
    out = Path(__file__).resolve().parent / "results" / (
        "postprocess.json" if args.poses is None else "postprocess_poses.json")
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
