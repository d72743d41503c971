"""The figures of docs/SYNTHETIC.md: contact sheets and the pose check.

    python docs/scripts/synthetic_figures.py --out docs [--poses REAL.json ...] [--seed 0]

writes ``synthetic_contact_sheet.png`` (16 frames, 4 × 4), ``synthetic_contact_sheet_overlay
.png`` (the same with the ground-truth court drawn over) and, given real pose files,
``synthetic_pose_check.png`` (sampler vs real distributions).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kalicalib.challenge import read_ground_truth
from kalicalib.files import write_image
from kalicalib.synthetic import PoseSampler, SyntheticRenderer
from kalicalib.synthetic.posestats import pose_statistics
from kalicalib.viz import draw_court, tile
from kalicalib.viz.plots import plot_pose_check

TILE = (480, 270)


def contact_sheets(renderer: SyntheticRenderer, indices: list[int], cols: int = 4
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(sheet, sheet with overlay) of the frames ``indices``, ``cols`` per row."""
    plain, overlaid = [], []
    for i in tqdm(indices, desc="frames", unit="frame"):
        result = renderer.frame(i)
        plain.append(result.image)
        overlaid.append(draw_court(result.image, result.camera))
    width = cols * TILE[0]
    return tile(plain, cols, width), tile(overlaid, cols, width)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="figures of docs/SYNTHETIC.md")
    parser.add_argument("--out", default="docs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--poses", nargs="*", default=[], help="real challenge pose files")
    parser.add_argument("--samples", type=int, default=400, help="sampled poses for the check")
    args = parser.parse_args(argv)
    out = Path(args.out)
    renderer = SyntheticRenderer(seed=args.seed)
    sheet, overlay = contact_sheets(renderer, [37 * k for k in range(16)])
    write_image(out / "synthetic_contact_sheet.png", sheet)
    write_image(out / "synthetic_contact_sheet_overlay.png", overlay)
    if args.poses:
        real = [cam for path in args.poses for cam in read_ground_truth(path)[1]]
        sampler = PoseSampler(args.seed)
        sampled = [sampler.view(i).camera for i in range(args.samples)]
        plot_pose_check(pose_statistics(sampled), pose_statistics(real),
                        out / "synthetic_pose_check.png")
    print(f"figures written to {out}/")


if __name__ == "__main__":
    main()
