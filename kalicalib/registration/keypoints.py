"""Heatmaps → keypoints: one sub-pixel position and a score per keypoint channel.

Two decoders (``method``):

- ``"channel"`` — the paper (§3.1): centre of mass of the whole softmax channel.
- ``"argmax"`` — the official code: centre of mass of the channel's probabilities over the
  pixels whose per-pixel argmax is that channel, here restricted to a window around the
  channel's peak so that stray pixels elsewhere cannot pull it.

Positions are in heatmap coordinates (cell centres at integers); :mod:`kalicalib.heatmaps`
converts them to input pixels. A keypoint whose heat touches the heatmap border has had
part of its blob cut off, so its centre of mass is biased inward: it is flagged in
``touches_border`` and the registration drops it when enough other points remain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, as_array

DECODERS = ("argmax", "channel")


@dataclass(frozen=True)
class Keypoints:
    """Decoded keypoints of one image.

    Attributes:
        points_hm: (K, 2) centre of mass (u, v) in heatmap coordinates; NaN if not detected.
        scores: (K,) peak probability of each channel, in [0, 1].
        detected: (K,) bool, score ≥ the decoder's ``min_score`` (and, for ``"argmax"``, the
            channel wins the argmax somewhere).
        touches_border: (K,) bool, the blob reaches the outermost heatmap cells.
    """

    points_hm: np.ndarray
    scores: np.ndarray
    detected: np.ndarray
    touches_border: np.ndarray


def softmax(logits: np.ndarray, axis: int = 0) -> np.ndarray:
    """Numerically stable softmax of ``logits`` (e.g. (C, h, w)) along ``axis``, float32."""
    x = np.asarray(logits, np.float32)
    e = np.subtract(x, x.max(axis=axis, keepdims=True))
    np.exp(e, out=e)
    e *= np.reciprocal(e.sum(axis=axis, keepdims=True))
    return e


def decode_keypoints(probs, n_keypoints: int, method: str = "argmax", min_score: float = 0.1,
                     window_hm: int = 12, border_fraction: float = 0.5) -> Keypoints:
    """Decode the first ``n_keypoints`` channels of ``probs`` (C, h, w) softmax probabilities.

    Args:
        probs: (C, h, w) probabilities, the background channel last (C > n_keypoints).
        method: ``"argmax"`` or ``"channel"`` (see the module docstring).
        min_score: a channel whose peak probability is below this is not detected.
        window_hm: half-size in heatmap cells of the ``"argmax"`` window around the peak.
        border_fraction: a blob touches the border when a border cell holds at least this
            fraction of its peak.
    """
    if method not in DECODERS:
        raise InputError(f"decoder: method must be one of {DECODERS}, got {method!r}")
    p = as_array(probs, (None, None, None), "heatmaps", dtype=np.float32)
    if p.shape[0] <= n_keypoints:
        raise InputError(f"heatmaps: {p.shape[0]} channels, expected more than {n_keypoints} "
                         "(keypoints + background)")
    if min(p.shape[1:]) < 2:
        raise InputError(f"heatmaps: {p.shape[1]}x{p.shape[2]} is too small")
    if method == "channel":
        return _decode_channel(p[:n_keypoints], min_score, border_fraction)
    return _decode_argmax(p, n_keypoints, min_score, window_hm, border_fraction)


def _border_max(weights: np.ndarray) -> np.ndarray:
    """(K,) largest value on the outermost cells of each (K, h, w) map."""
    return np.maximum.reduce([weights[:, 0, :].max(1), weights[:, -1, :].max(1),
                              weights[:, :, 0].max(1), weights[:, :, -1].max(1)])


def _centre_of_mass(weights: np.ndarray, u0=0, v0=0) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) centres of mass of (K, h, w) weights, offset by the window origin; (K,) mass."""
    mass_v = weights.sum(axis=2)  # (K, h)
    mass_u = weights.sum(axis=1)  # (K, w)
    mass = mass_v.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = mass_u @ np.arange(weights.shape[2], dtype=np.float64) / mass
        v = mass_v @ np.arange(weights.shape[1], dtype=np.float64) / mass
    return np.stack([u + u0, v + v0], axis=1), mass


def _decode_channel(p: np.ndarray, min_score: float, border_fraction: float) -> Keypoints:
    points, mass = _centre_of_mass(p)
    scores = p.reshape(len(p), -1).max(axis=1)
    detected = (scores >= min_score) & (mass > 0)
    touches = _border_max(p) >= border_fraction * scores
    points[~detected] = np.nan
    return Keypoints(points, np.clip(scores, 0, 1).astype(np.float64), detected,
                     touches & detected)


def _decode_argmax(p: np.ndarray, n_keypoints: int, min_score: float, window_hm: int,
                   border_fraction: float) -> Keypoints:
    labels = p.argmax(axis=0)
    h, w = labels.shape
    points = np.full((n_keypoints, 2), np.nan)
    scores = np.zeros(n_keypoints)
    touches = np.zeros(n_keypoints, bool)
    # each channel's peak inside its own region: the cell with the largest winning
    # probability among those it wins (group cells by label, sort by probability)
    cells = np.flatnonzero(labels.ravel() < n_keypoints)  # few: most cells are background
    cell_labels = labels.ravel()[cells]
    winning = p.reshape(len(p), -1)[cell_labels, cells]
    order = np.lexsort((winning, cell_labels))
    last = np.flatnonzero(np.diff(cell_labels[order], append=-1))
    ks, peak_cells = cell_labels[order][last], cells[order][last]
    pv, pu = np.divmod(peak_cells, w)
    # every peak's window at once: the labels padded by the window, so windows cut by the
    # border hold zeros there (no mass, no effect on the centre of mass or the ring)
    r = window_hm
    mine = np.pad(labels, r, constant_values=-1)
    dv, du = np.mgrid[0: 2 * r + 1, 0: 2 * r + 1]
    rows, cols = pv[:, None, None] + dv, pu[:, None, None] + du  # padded coordinates
    # cells outside the map are labelled -1 in ``mine``: their (clipped) heat is masked out
    heat = p[ks[:, None, None], np.clip(rows - r, 0, h - 1), np.clip(cols - r, 0, w - 1)]
    windows = np.where(mine[rows, cols] == ks[:, None, None], heat, 0.0)
    scores[ks] = p[ks, pv, pu]
    points[ks] = _centre_of_mass(windows, pu - r, pv - r)[0]
    # the window's cells on the image border: row 0 sits at window row r − pv, and so on
    k = np.arange(len(ks))
    ring = np.zeros(len(ks))
    for on, line in ((pv <= r, windows[k, np.clip(r - pv, 0, 2 * r)]),
                     (pv >= h - 1 - r, windows[k, np.clip(h - 1 - pv + r, 0, 2 * r)]),
                     (pu <= r, windows[k, :, np.clip(r - pu, 0, 2 * r)]),
                     (pu >= w - 1 - r, windows[k, :, np.clip(w - 1 - pu + r, 0, 2 * r)])):
        ring = np.where(on, np.maximum(ring, line.max(axis=1)), ring)
    touches[ks] = ring >= border_fraction * scores[ks]
    won = np.zeros(n_keypoints, bool)
    won[ks] = True
    detected = won & (scores >= min_score)
    points[~detected] = np.nan
    return Keypoints(points, np.clip(scores, 0, 1), detected, touches & detected)
