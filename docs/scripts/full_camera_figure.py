"""The figure of docs/MODEL.md's full-camera section: a 1920×1080 broadcast frame with lens
distortion (a held-out real pose, appearance families training never draws), registered by
the bundled model, its court, backboards and rims drawn through the estimated camera and
lens, with the estimates against the truth in the caption.

    python docs/scripts/full_camera_figure.py --out docs/full_camera_overlay.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from kalicalib.camera import Camera
from kalicalib.challenge import read_ground_truth
from kalicalib.files import write_image
from kalicalib.registration import Registrar
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.viz.overlay import draw_caption, overlay_image

POSES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "poses" / "dsr_val.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/full_camera_overlay.png")
    parser.add_argument("--view", type=int, default=10, help="index in dsr_val.json")
    parser.add_argument("--k1", type=float, default=-0.09)
    args = parser.parse_args()
    pose = read_ground_truth(POSES)[1][args.view]
    f = 960 / np.tan(np.deg2rad(20))  # a 40° horizontal field of view at 1920 wide
    truth = Camera(K=[[f, 0, 959.5], [0, f, 539.5], [0, 0, 1]], R=pose.R, T=pose.T,
                   kc=[args.k1, 0, 0, 0, 0], image_size=(1920, 1080))
    renderer = SyntheticRenderer(seed=3, appearance=AppearanceConfig(families="holdout"))
    image = renderer.render_camera(truth, args.view).image
    reg = Registrar.from_checkpoint().register(image)
    cam = reg.camera
    text = (f"focal {cam.K[0, 0]:.0f} px (true {f:.0f}), principal point "
            f"({cam.K[0, 2]:.0f}, {cam.K[1, 2]:.0f}) (true 960, 540), k1 {cam.kc[0]:.3f} "
            f"(true {args.k1:.3f}), centre error {np.linalg.norm(cam.C - truth.C):.0f} cm")
    out = draw_caption(overlay_image(image, reg), text)
    write_image(Path(args.out), cv2.resize(out, (960, 540), interpolation=cv2.INTER_AREA))
    print(text)


if __name__ == "__main__":
    main()
