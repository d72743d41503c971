"""Keyframes carried through the tracking chain, fused per frame.

Within a chain (frames linked by tracked image homographies ``G_t``: frame t−1 px → frame t
px) the network's registration ``H_k`` of keyframe ``k`` predicts every frame t of the
chain: ``H_t⁽ᵏ⁾ = F_t F_k⁻¹ H_k`` with ``F_t`` the product of the G's from the chain's start.
Each frame takes the keyframes of its chain, weighted by confidence and closeness in time,
back-projects a grid of its own pixels through each prediction, rejects the predictions far
from the weighted median (a wrong keyframe, a fallback) and fits its homography to the
weighted mean of the rest. Keyframe errors average out, bad keyframes are outvoted, and the
result moves as smoothly as the tracking.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import check_config


@dataclass(frozen=True)
class AnchorConfig:
    time_constant_frames: float = 60.0  # a keyframe's weight falls by e over this many frames
    reject_cm: float = 120.0  # predictions this far from the median (mean over the grid) drop
    grid: tuple[int, int] = (4, 3)  # image points per frame, over the lower 60 % of the image

    def __post_init__(self):
        check_config([(self.time_constant_frames > 0, "time_constant_frames must be > 0"),
                      (self.reject_cm > 0, "reject_cm must be > 0")], "AnchorConfig")


def frame_grid_px(image_size: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """(n, 2) pixels spread over the lower 60 % of the image, where the floor usually is."""
    w, h = image_size
    us = np.linspace(0.05, 0.95, grid[0]) * (w - 1)
    vs = np.linspace(0.4, 0.98, grid[1]) * (h - 1)
    return np.array([(u, v) for v in vs for u in us], float)


def _to_court(H_court_to_image: np.ndarray, px: np.ndarray) -> np.ndarray:
    """(n, 2) court cm of pixels ``px``; NaN where they are at or above the horizon."""
    return _to_court_many(H_court_to_image[None], px)[0]


def _to_court_many(Hs_court_to_image: np.ndarray, px: np.ndarray) -> np.ndarray:
    """(F, n, 2) court cm of pixels ``px`` (n, 2) through each of (F, 3, 3) homographies."""
    X = np.einsum("fij,nj->fni", np.linalg.inv(Hs_court_to_image),
                  np.column_stack([px, np.ones(len(px))]))
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = X[..., :2] / X[..., 2:3]
    # the side of the horizon: that of the lowest pixel, which shows the floor
    sign = np.sign(X[:, np.argmax(px[:, 1]), 2])
    xy[(X[..., 2] * sign[:, None]) <= 0] = np.nan
    return xy


def extend_chain(chains: list[tuple[int, np.ndarray]], step: np.ndarray | None) -> None:
    """Append the next frame's ``(chain id, F_t)``; ``step`` maps frame t−1 → t (None: a new
    chain starts)."""
    if not chains or step is None:
        chains.append((chains[-1][0] + 1 if chains else 0, np.eye(3)))
    else:
        F = step @ chains[-1][1]
        chains.append((chains[-1][0], F / F[2, 2]))


def chain_transforms(steps: list[np.ndarray | None]) -> list[tuple[int, np.ndarray]]:
    """Per frame ``(chain id, F_t)``: ``steps[t]`` maps frame t−1 → t (None: chain breaks)."""
    out: list[tuple[int, np.ndarray]] = []
    for G in steps:
        extend_chain(out, G)
    return out


@dataclass
class Keyframe:
    frame: int  # index within the shot
    H: np.ndarray  # court → image px of the keyframe
    confidence: float
    network: bool = True  # False: the followed view stood in for a worse registration
    corrected: bool = False  # a person's correction, or the view tracked back from one


def fuse(t: int, chains: list[tuple[int, np.ndarray]], keyframes: list[Keyframe],
         image_size: tuple[int, int], config: AnchorConfig = AnchorConfig(),
         available: int | None = None) -> tuple[np.ndarray | None, list[int]]:
    """Homography (court → image px) of frame ``t`` from the keyframes of its chain.

    ``available``: only keyframes with ``frame <= available`` (causal use). Returns
    ``(H or None, frames of the keyframes that were kept)``.
    """
    chain_t, F_t = chains[t]
    px = frame_grid_px(image_size, config.grid)
    preds, weights, frames = [], [], []
    for kf in keyframes:
        if available is not None and kf.frame > available:
            continue
        chain_k, F_k = chains[kf.frame]
        if chain_k != chain_t:
            continue
        H = F_t @ np.linalg.solve(F_k, kf.H)
        court = _to_court(H, px)
        preds.append(court)
        weights.append(max(kf.confidence, 1e-3)
                       * np.exp(-abs(t - kf.frame) / config.time_constant_frames))
        frames.append(kf.frame)
    if not preds:
        return None, []
    P, w = np.stack(preds), np.asarray(weights)  # (K, n, 2), (K,)
    finite = np.isfinite(P).all(axis=(0, 2))  # grid points in front for every prediction
    if finite.sum() < 4:
        return None, []
    P, px = P[:, finite], px[finite]
    median = _weighted_medians(P, w)
    dist = np.linalg.norm(P - median, axis=2).mean(axis=1)
    keep = dist <= config.reject_cm
    if not keep.any():
        keep = dist == dist.min()
    mean = (P[keep] * w[keep, None, None]).sum(0) / w[keep].sum()
    H, _ = cv2.findHomography(mean, px, 0)
    if H is None:
        return None, []
    return H / H[2, 2], [f for f, k in zip(frames, keep) if k]


def _weighted_medians(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted median over axis 0 of (K, ...) ``values`` with (K,) ``weights``: the
    smallest value whose cumulative weight reaches half the total."""
    flat = values.reshape(len(values), -1)
    order = np.argsort(flat, axis=0, kind="stable")
    cum = np.cumsum(weights[order], axis=0)
    pick = (cum < 0.5 * cum[-1]).sum(axis=0)
    rows = np.take_along_axis(order, pick[None], axis=0)[0]
    return flat[rows, np.arange(flat.shape[1])].reshape(values.shape[1:])
