"""Figures people look at instead of reading numbers: tiled overviews and training samples."""

from __future__ import annotations

import cv2
import numpy as np

from ..court import PAPER_GRID, KeypointGrid
from .overlay import draw_points


def tile(images: list[np.ndarray], cols: int = 2, width: int = 960) -> np.ndarray:
    """Images of one size resized (area averaging) and tiled ``cols`` per row into an image
    ``width`` px wide; a short last row is padded with black."""
    h, w = images[0].shape[:2]
    scale = width / (cols * w)
    small = [cv2.resize(im, (int(w * scale), int(h * scale)), interpolation=cv2.INTER_AREA)
             for im in images]
    blank = np.zeros_like(small[0])
    rows = [np.hstack(small[i:i + cols] + [blank] * (cols - len(small[i:i + cols])))
            for i in range(0, len(small), cols)]
    return np.vstack(rows)


def _channel_colours_bgr(n: int) -> np.ndarray:
    """(n, 3) uint8 distinct colours, one per keypoint channel."""
    hues = (np.arange(n) * 37 % 180).astype(np.uint8)  # 37 is coprime to 180: spread hues
    hsv = np.stack([hues, np.full(n, 220, np.uint8), np.full(n, 255, np.uint8)], axis=1)
    return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2BGR)[0]


def sample_figure(sample: dict, grid: KeypointGrid = PAPER_GRID,
                  stride: int = 4) -> np.ndarray:
    """A BGR figure of one :meth:`TrainingDataset.sample`: left, the augmented input with its
    target disks blended in and the keypoint labels; right, the target label map (each cell's
    channel, background black) at heatmap resolution, enlarged ``stride`` times.

    ``docs/augmented_sample.png`` is ``kalicalib render --random 8 --seed 11 --write-instants
    --out R`` then ``kalicalib dataset sample R/instants --split all --index 1 --out ...``.
    """
    image = cv2.cvtColor(sample["image_rgb"], cv2.COLOR_RGB2BGR)
    h, w = image.shape[:2]
    target = sample["target"]
    colours = _channel_colours_bgr(target.shape[0] - 1)
    labels_hm = np.where(target[-1] > 0.5, -1, target[:-1].argmax(axis=0))
    label_map = np.where(labels_hm[..., None] >= 0, colours[np.maximum(labels_hm, 0)], 0)
    label_map = cv2.resize(label_map.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    disks = labels_hm >= 0
    disks = cv2.resize(disks.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    left = image.copy()
    left[disks] = (0.35 * left[disks] + 0.65 * label_map[disks]).astype(np.uint8)
    visible = sample["visible"]
    names = [f"{k}" if k < grid.n_grid else ("rimL" if k == grid.n_grid else "rimR")
             for k in range(len(visible))]
    points = np.where(visible[:, None], sample["keypoints_px"], np.nan)
    left = draw_points(left, points, (255, 255, 255), radius=1, labels=names)
    canvas = np.concatenate([left, label_map], axis=1)
    caption = (f"{sample['key']}   flipped: {'yes' if sample['flipped'] else 'no'}   "
               f"visible keypoints: {int(visible.sum())}   disk radius and label map at 1/{stride}")
    bar = np.full((28, canvas.shape[1], 3), 30, np.uint8)
    cv2.putText(bar, caption, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (230, 230, 230), 1,
                cv2.LINE_AA)
    return np.concatenate([canvas, bar], axis=0)
