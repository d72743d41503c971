"""The full 3-D camera, measured: focal length, principal point, k1, camera centre, rims, ball.

Frames are rendered from the 164 held-out real poses (dsr_val.json) with exact cameras, in
the appearance families training never draws (``--appearance holdout``), and registered by
the bundled model and by the oracle (ground-truth heatmaps):

- ``full``: full broadcast frames, 1280×720 (so ``--principal-point auto`` means centre): the
  real pose's R, T with a centred principal point and a horizontal field of view of 34–50°;
- ``crops``: the challenge views themselves (960×540, principal point anywhere), only those
  with a rim in view; the centre assumption against the estimate, and how often the
  principal point's error lies within 1 and 2 × its reported standard error. ``--shifts N``
  adds N more crops of each view, the window moved by up to a quarter of the frame each way
  (the principal point with it): more views for a decision on the small pose pool;
- ``lens``: full frames with k1 in the real cameras' range (−0.12 … −0.05);
- ``ball``: a ball 1–4 m above the floor, 8–20 m from the camera, in full frames at
  2560×1440 (a 40–90 px ball: the diameter is measured to a fraction of a pixel); its
  centre and diameter are measured from the rendered pixels (a crisp render with the ball
  against the same render without it, :func:`kalicalib.synthetic.scene.measure_ball`); the
  model registers the photometric render.

Choices of the camera stage are made on the training pose pool (``--poses
../shared/data/poses/dsr_val_2022-04.json --limit 97 --out F``), and the held-out poses are
measured once afterwards.

Usage: python benchmarks/eval_camera.py [--limit N] [--sets S ...] [--poses P] [--shifts N]
       [--out benchmarks/results/camera.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kalicalib.ball import ball_position
from kalicalib.camera import Camera
from kalicalib.challenge import read_ground_truth
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import Registrar, RegistrationConfig, register_heatmaps
from kalicalib.registration.calibrate import CameraConfig
from kalicalib.registration.lens import LensConfig
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.synthetic.render import render_frame
from kalicalib.synthetic.scene import Ball, measure_ball
from kalicalib.synthetic.seeding import stream_rng

REPO = Path(__file__).resolve().parents[1]
POSES = REPO.parent / "shared" / "data" / "poses" / "dsr_val.json"
FULL_SIZE = (1280, 720)
SEED = 990014
RIMS_CM = PAPER_GRID.points_cm[PAPER_GRID.n_grid:]
DEFAULT = RegistrationConfig()
# what the camera was before: the floor-exact member nearest the image centre, no lens
PREVIOUS = RegistrationConfig(camera=CameraConfig(principal_point="free", backboards=False),
                              lens=LensConfig(enabled=False))


def full_frame_camera(pose: Camera, rng, k1: float = 0.0) -> Camera:
    """The real pose's R, T with a centred principal point, hfov 34–50°, optional k1."""
    w, h = FULL_SIZE
    f = w / 2 / np.tan(np.deg2rad(rng.uniform(34, 50)) / 2)
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    return Camera(K=K, R=pose.R, T=pose.T, kc=np.array([k1, 0, 0, 0, 0.0]), image_size=FULL_SIZE)


def shifted_crops(cameras, shifts: int, rng) -> list[Camera]:
    """Each camera, then ``shifts`` more of it through windows moved by up to ¼ of the frame."""
    out = []
    for camera in cameras:
        w, h = camera.image_size
        out.append(camera)
        out += [camera.cropped(rng.uniform(-w / 4, w / 4), rng.uniform(-h / 4, h / 4), (w, h))
                for _ in range(shifts)]
    return out


def in_view(camera: Camera, points_cm: np.ndarray, margin: float = 5.0) -> np.ndarray:
    uv, ok = camera.world_to_image(points_cm)
    w, h = camera.image_size
    with np.errstate(invalid="ignore"):
        return ok & (uv[:, 0] > margin) & (uv[:, 0] < w - margin) & (uv[:, 1] > margin) & (
            uv[:, 1] < h - margin)


def register(registrar: Registrar | None, camera: Camera, image, config: RegistrationConfig):
    """The bundled model's registration (``registrar``) or the oracle's (None)."""
    if registrar is not None:
        registrar.config = config
        return registrar.register(image)
    probs = frame_targets(camera, PAPER_GRID, camera.image_size)["target"]
    return register_heatmaps(probs, PAPER_GRID, camera.image_size, config, image_bgr=image)


def camera_errors(est: Camera, truth: Camera) -> dict:
    rims = in_view(truth, RIMS_CM)
    rim_px = np.linalg.norm(est.world_to_image(RIMS_CM)[0] - truth.world_to_image(RIMS_CM)[0],
                            axis=1)
    return {"focal_pct": float(100 * abs(est.K[0, 0] / truth.K[0, 0] - 1)),
            "pp_px": float(np.linalg.norm(est.K[:2, 2] - truth.K[:2, 2])),
            "centre_cm": float(np.linalg.norm(est.C - truth.C)),
            "rim_px": float(np.mean(rim_px[rims])) if rims.any() else None,
            "k1": float(est.kc[0]),
            "floor_cm": float(per_image_errors_cm(est.P[None], truth.P[None],
                                                  *truth.image_size)[0])}


def summary(rows: list[dict]) -> dict:
    out = {"n": len(rows)}
    for key in ("focal_pct", "pp_px", "centre_cm", "rim_px", "floor_cm", "k1_pct",
                "height_pct", "calibrate_ms"):
        values = np.array([r[key] for r in rows if r.get(key) is not None], float)
        if len(values):
            out[key] = {"median": float(np.median(values)), "mean": float(np.mean(values))}
    sigmas = np.array([r["pp_sigmas"] for r in rows if "pp_sigmas" in r])
    if len(sigmas):  # a 2-D Gaussian error lies within 1 / 2 × |σ| 63 / 98 % of the time
        out["pp_std_check"] = {"with_std": len(sigmas),
                               "within_1_sigma": float(np.mean(sigmas <= 1)),
                               "within_2_sigma": float(np.mean(sigmas <= 2))}
    sigmas = np.array([r["k1_sigmas"] for r in rows if "k1_sigmas" in r])
    if len(sigmas):  # a 1-D Gaussian error lies within 1 / 2 σ 68 / 95 % of the time
        out["k1_std_check"] = {"with_std": len(sigmas),
                               "within_1_sigma": float(np.mean(sigmas <= 1)),
                               "within_2_sigma": float(np.mean(sigmas <= 2))}
    return out


def run_frames(kind: str, cameras, renderer, registrar, configs, limit, rng) -> dict:
    results = {name: [] for name in configs}
    n = 0
    for i, pose in enumerate(tqdm(cameras, desc=kind, unit="view", leave=False)):
        if n >= limit:
            break
        if kind == "crops":
            truth = pose
            if not in_view(truth, RIMS_CM).any():
                continue
        else:
            k1 = rng.uniform(-0.12, -0.05) if kind == "lens" else 0.0
            truth = full_frame_camera(pose, rng, k1)
        n += 1
        image = renderer.render_camera(truth, i).image
        for name, config in configs.items():
            for source, reg_ in (("model", registrar), ("oracle", None)):
                reg = register(reg_, truth, image, config)
                if not reg.ok:
                    results[name].append({"source": source, "fallback": True})
                    continue
                row = {"source": source, "fallback": False, **camera_errors(reg.camera, truth),
                       "calibrate_ms": reg.timings_ms.get("calibrate")}
                prov = reg.camera_provenance or {}
                row["pp_source"] = prov.get("principal_point_px", {}).get("source", "")
                std = prov.get("principal_point_px", {}).get("std")
                if std is not None and np.linalg.norm(std) > 0:  # the error in reported σ
                    row["pp_sigmas"] = row["pp_px"] / float(np.linalg.norm(std))
                row["k1_source"] = prov.get("k1", {}).get("source", "")
                if kind == "lens" and row["k1_source"].startswith("estimated"):
                    row["k1_pct"] = 100 * abs(reg.camera.kc[0] / truth.kc[0] - 1)
                    if prov["k1"].get("std"):
                        row["k1_sigmas"] = abs(reg.camera.kc[0] - truth.kc[0]) / prov["k1"]["std"]
                results[name].append(row)
    return {name: {source: {**summary([r for r in rows if r["source"] == source
                                       and not r["fallback"]]),
                            "fallbacks": sum(r["fallback"] for r in rows if r["source"] == source),
                            "k1_estimated": sum(r.get("k1_source", "").startswith("estimated")
                                                for r in rows if r["source"] == source)}
                   for source in ("model", "oracle")}
            for name, rows in results.items()}


def run_balls(cameras, renderer, registrar, limit, rng) -> dict:
    rows = []
    for i, pose in enumerate(tqdm(cameras, desc="ball", unit="view", leave=False)):
        if len(rows) >= limit:
            break
        truth = full_frame_camera(pose, rng).scaled(2.0)  # 2560×1440: the ball ~40–90 px
        for _ in range(50):  # a ball 1–4 m up, 8–20 m away, in view
            floor = np.array([rng.uniform(0, 2800), rng.uniform(0, 1500)])
            centre = np.array([*floor, -rng.uniform(100, 400)])
            if 800 <= np.linalg.norm(centre - truth.C) <= 2000 and in_view(truth, centre[None],
                                                                          40)[0]:
                break
        else:
            continue
        arena = renderer.arena(renderer.arena_key(i // 2))
        crisp = dataclasses.replace(renderer.appearance, players=False, motion_blur=False,
                                    noise=False, jpeg=False, score_bar=False)
        images = [render_frame(truth, arena, items, stream_rng(SEED, "ball", i), crisp).image
                  for items in ([Ball(centre, colour_bgr=(255, 255, 255))],
                                [Ball(centre, colour_bgr=(0, 0, 0))])]
        measured = measure_ball(*images)  # what a good detector would report
        projected = truth.world_to_image(centre[None])[0][0]
        if measured is None or np.linalg.norm(measured[0] - projected) > 1.0:
            continue  # hidden, or partly (behind a backboard or player): no clean outline
        photo = render_frame(truth, arena, [Ball(centre)], stream_rng(SEED, "photo", i),
                             renderer.appearance).image  # what the model registers
        row = {}
        for source, camera in (("oracle", truth), ("model", registrar.register(photo).camera)):
            est = ball_position(camera, *measured)
            row[source] = float(100 * abs(est[2] / centre[2] - 1))
        rows.append(row)
    return {source: summary([{"height_pct": r[source]} for r in rows])
            | {"within_10pct": float(np.mean([r[source] <= 10 for r in rows])),
               "within_25pct": float(np.mean([r[source] <= 25 for r in rows]))}
            for source in ("oracle", "model")}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=48, help="frames per set")
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "camera.json"))
    parser.add_argument("--sets", nargs="+", default=["full", "crops", "lens", "ball"],
                        choices=["full", "crops", "lens", "ball"])
    parser.add_argument("--poses", type=Path, default=POSES,
                        help="challenge-format poses; for decisions, the training pose pool "
                             "(dsr_val_2022-04.json) instead of the held-out ones")
    parser.add_argument("--shifts", type=int, default=0,
                        help="crops: this many more windows of each view, shifted")
    args = parser.parse_args()
    if not args.poses.is_file():
        sys.exit(f"{args.poses}: the poses are not available")
    _, cameras = read_ground_truth(args.poses)
    renderer = SyntheticRenderer(SEED, appearance=AppearanceConfig(families="holdout"))
    registrar = Registrar.from_checkpoint()
    # one stream per set, so that a set draws the same frames whichever others run
    rng = {name: stream_rng(SEED, f"eval_camera {name}") for name in ("full", "lens", "ball")}
    shift_rng = np.random.default_rng(SEED + 1)
    configs = {"previous": PREVIOUS, "default": DEFAULT}
    runs = {
        "full": lambda: run_frames("full", cameras, renderer, registrar, configs, args.limit,
                                   rng["full"]),
        "crops": lambda: run_frames("crops", shifted_crops(cameras, args.shifts, shift_rng),
                                    renderer, registrar, {
            **configs, "rim keypoints": dataclasses.replace(
                DEFAULT, camera=CameraConfig(rim_keypoints=True))}, args.limit, None),
        "lens": lambda: run_frames("lens", cameras, renderer, registrar, {
            "no lens": dataclasses.replace(DEFAULT, lens=LensConfig(enabled=False)),
            "default": DEFAULT}, args.limit, rng["lens"]),
        "ball": lambda: run_balls(cameras, renderer, registrar, args.limit, rng["ball"])}
    results = {"poses": args.poses.name, "appearance": "holdout", "seed": SEED,
               **{name: runs[name]() for name in args.sets}}
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    main()
