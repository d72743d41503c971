"""The figure of docs/REGISTRATION.md: one challenge-style frame (a held-out real pose, the
appearance families training never draws) through the registration's stages — the input,
the network's keypoint heatmaps, the decoded keypoints with RANSAC's verdict, and the court
drawn through the final camera, with the official metric against the true camera.

    python docs/scripts/registration_figure.py --out docs/registration_stages.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kalicalib.challenge import read_ground_truth  # noqa: E402
from kalicalib.metric import per_image_errors_cm  # noqa: E402
from kalicalib.registration import Registrar, softmax  # noqa: E402
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer  # noqa: E402
from kalicalib.viz.overlay import (INLIER_BGR, OUTLIER_BGR, UNUSED_BGR, draw_points,  # noqa: E402
                                   overlay_image)

POSES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "poses" / "dsr_val.json"


def heatmap_panel(image_bgr: np.ndarray, probs: np.ndarray, n_grid: int) -> np.ndarray:
    """The frame darkened, with the largest keypoint probability of each cell in colour.

    probs: (C, h, w) softmax heatmaps; the first ``n_grid`` channels are the grid points.
    """
    peak = probs[:n_grid].max(axis=0)
    peak = cv2.resize(peak, (image_bgr.shape[1], image_bgr.shape[0]),
                      interpolation=cv2.INTER_LINEAR)
    colour = cv2.applyColorMap(np.uint8(255 * np.clip(peak / max(peak.max(), 1e-6), 0, 1)),
                               cv2.COLORMAP_INFERNO)
    return cv2.addWeighted(image_bgr // 3, 1.0, colour, 0.9, 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/registration_stages.png")
    parser.add_argument("--view", type=int, default=32, help="index in dsr_val.json")
    parser.add_argument("--seed", type=int, default=990001)
    args = parser.parse_args()
    truth = read_ground_truth(POSES)[1][args.view]
    renderer = SyntheticRenderer(seed=args.seed, appearance=AppearanceConfig(families="holdout"))
    image = renderer.render_camera(truth, args.view).image

    registrar = Registrar.from_checkpoint()
    logits = np.asarray(registrar.network(registrar.preprocess([image])))[0]
    probs = softmax(logits, axis=0)
    reg = registrar.register(image)
    error_cm = float(per_image_errors_cm(reg.camera.P[None], truth.P[None])[0])

    colours = np.where(reg.inliers[:, None], INLIER_BGR,
                       np.where(reg.used[:, None], OUTLIER_BGR, UNUSED_BGR))
    panels = [
        (image, "1. the frame (960×540, BGR)"),
        (heatmap_panel(image, probs, registrar.grid.n_grid),
         "2. network: 91 grid + 2 rim heatmaps (max shown)"),
        (draw_points(image // 2 + 64, reg.keypoints_px, colours, radius=5),
         "3. keypoints: RANSAC inliers green, outliers red"),
        (overlay_image(image, reg),
         f"4. camera, court drawn through it: {reg.status}, confidence "
         f"{reg.confidence:.2f}, metric {error_cm:.1f} cm"),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.2), dpi=100)
    for ax, (panel, title) in zip(axes.ravel(), panels):
        ax.imshow(cv2.cvtColor(panel, cv2.COLOR_BGR2RGB))
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"{args.out}: view {args.view}, {reg.status}, {error_cm:.2f} cm, "
          f"{int(reg.inliers.sum())} inliers, line alignment {reg.line_alignment}")


if __name__ == "__main__":
    main()
