"""Training targets: keypoint projections and the per-keypoint disk heatmaps.

The network classifies every heatmap cell (1/``stride`` of the input) into one of the
keypoints or the background (paper §3.3). The target of a visible keypoint is a filled disk
at heatmap resolution; the last channel is the background, ``1 − union`` of the disks.

Conventions: pixels are OpenCV's (centres at integers); heatmap cells relate to input pixels
only through :func:`kalicalib.heatmaps.image_to_heatmap_px`, which the decoder inverts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..court import KeypointGrid
from ..errors import InputError, as_array
from ..heatmaps import HEATMAP_STRIDE, heatmap_size, heatmap_to_image_px, image_to_heatmap_px

# The paper (§3.3) uses "a disk with a radius of 10 pixels" on 960×540 inputs; at the 1/4
# heatmap scale that is 2.5 cells. The official release draws 5 cells (20 input px) instead.
PAPER_RADIUS_HM = 2.5
OFFICIAL_CODE_RADIUS_HM = 5.0


@dataclass(frozen=True)
class TargetConfig:
    """How heatmap targets are drawn.

    ``radius_hm`` is the disk radius in heatmap cells. The default, 2.5 cells, is the paper's
    10 px read at the 960×540 input scale: the paper is this project's specification, and a
    small disk keeps neighbouring far-side keypoints (often < 10 cells apart after
    perspective) from overlapping, so fewer centres of mass are biased. Use
    ``OFFICIAL_CODE_RADIUS_HM`` (5 cells) to reproduce the released code.
    """

    radius_hm: float = PAPER_RADIUS_HM
    stride: int = HEATMAP_STRIDE

    def __post_init__(self):
        if not self.radius_hm > 0:
            raise InputError(f"radius_hm: must be positive, got {self.radius_hm}")
        if int(self.stride) != self.stride or self.stride < 1:
            raise InputError(f"stride: must be a positive integer, got {self.stride}")


def _inside_image(points_px: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Inside the image area: pixel (0, 0) covers [-0.5, 0.5)², the image [-0.5, W - 0.5)."""
    w, h = image_size
    u, v = points_px[:, 0], points_px[:, 1]
    with np.errstate(invalid="ignore"):
        return (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)


def project_keypoints(camera: Camera, grid: KeypointGrid,
                      image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Project the grid's keypoints (floor grid, then rims at z = -rim height).

    Args:
        camera: the camera of the image (lens distortion honoured).
        grid: the keypoint grid; K = ``grid.n_keypoints``.
        image_size: (width, height) in px.
    Returns:
        ``(points_px, visible)``: (K, 2) float64 pixels (NaN behind the camera) and a (K,)
        bool mask of keypoints in front of the camera and inside the image area
        ``[-0.5, W - 0.5) × [-0.5, H - 0.5)``.
    """
    # world_to_image's mask also drops points where the lens model would fold back
    points_px, valid = camera.world_to_image(grid.points_cm)
    return points_px, valid & _inside_image(points_px, image_size)


def _disk_cells(centre_hm: np.ndarray, radius_hm: float,
                size_hm: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, bool]:
    """Cells (rows, cols) whose centres lie within ``radius_hm`` of ``centre_hm`` (x, y),
    clipped to the heatmap, and whether the disk lies wholly inside it."""
    w, h = size_hm
    x, y = centre_hm
    r = int(np.ceil(radius_hm))
    cols = np.arange(int(np.floor(x)) - r, int(np.ceil(x)) + r + 1)
    rows = np.arange(int(np.floor(y)) - r, int(np.ceil(y)) + r + 1)
    cc, rr = np.meshgrid(cols, rows)
    inside = (cc - x) ** 2 + (rr - y) ** 2 <= radius_hm ** 2
    cc, rr = cc[inside], rr[inside]
    on_map = (cc >= 0) & (cc < w) & (rr >= 0) & (rr < h)
    return rr[on_map], cc[on_map], bool(on_map.all()) and cc.size > 0


def draw_targets(points_px, visible, image_size: tuple[int, int], n_channels: int,
                 radius_hm: float = PAPER_RADIUS_HM,
                 stride: int = HEATMAP_STRIDE) -> tuple[np.ndarray, np.ndarray]:
    """Disk targets and, per keypoint, whether its disk is complete.

    Overlaps: a cell inside several disks goes to the keypoint whose exact position is
    nearest (ties: the lower index), so every cell is one-hot — a proper target for the
    softmax cross-entropy — and the background is exactly ``1 − union``.

    ``disk_complete[k]`` is True when keypoint k is visible and its disk is neither cut by
    the heatmap border nor by a nearer keypoint's disk: only then does the disk's centre of
    mass (through :func:`kalicalib.heatmaps.heatmap_to_image_px`) approximate the keypoint
    without bias. It is False for invisible keypoints.

    Args:
        points_px: (K, 2) input-image pixels (NaN allowed where not visible).
        visible: (K,) bool; only these keypoints get a disk.
        image_size: (width, height) of the input, a multiple of ``stride``.
        n_channels: K + 1 (the last channel is the background).
        radius_hm: disk radius in heatmap cells.
        stride: input px per heatmap cell.
    Returns:
        ``(target, disk_complete)``: (n_channels, H/stride, W/stride) float32 and (K,) bool.
    """
    visible = np.asarray(visible, bool)
    pts = np.asarray(points_px, float)
    if pts.ndim != 2 or pts.shape[1] != 2 or visible.shape != (len(pts),):
        raise InputError(f"points_px/visible: expected (K, 2) and (K,), got "
                         f"{pts.shape} and {visible.shape}")
    if n_channels != len(pts) + 1:
        raise InputError(f"n_channels: expected K + 1 = {len(pts) + 1}, got {n_channels}")
    if not np.all(np.isfinite(pts[visible])):
        raise InputError("points_px: visible keypoints must have finite pixels")
    w_hm, h_hm = heatmap_size(image_size, stride)
    centres = image_to_heatmap_px(np.where(visible[:, None], pts, 0.0), stride)
    owner = np.full((h_hm, w_hm), -1, np.int64)
    best_d2 = np.full((h_hm, w_hm), np.inf)
    complete = np.zeros(len(pts), bool)
    cells: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for k in np.flatnonzero(visible):
        rr, cc, whole = _disk_cells(centres[k], radius_hm, (w_hm, h_hm))
        d2 = (cc - centres[k, 0]) ** 2 + (rr - centres[k, 1]) ** 2
        wins = d2 < best_d2[rr, cc]
        owner[rr[wins], cc[wins]] = k
        best_d2[rr[wins], cc[wins]] = d2[wins]
        cells[k] = (rr, cc)
        complete[k] = whole
    target = np.zeros((n_channels, h_hm, w_hm), np.float32)
    rows, cols = np.nonzero(owner >= 0)
    target[owner[rows, cols], rows, cols] = 1.0
    target[-1] = owner < 0  # 1 − union: cells are one-hot
    for k, (rr, cc) in cells.items():
        complete[k] &= bool(np.all(owner[rr, cc] == k))
    return target, complete


def heatmap_targets(points_px, visible, image_size: tuple[int, int], n_channels: int,
                    radius_hm: float = PAPER_RADIUS_HM,
                    stride: int = HEATMAP_STRIDE) -> np.ndarray:
    """(n_channels, H/stride, W/stride) float32 disk targets; see :func:`draw_targets`."""
    return draw_targets(points_px, visible, image_size, n_channels, radius_hm, stride)[0]


def frame_targets(camera: Camera, grid: KeypointGrid, image_size: tuple[int, int],
                  config: TargetConfig = TargetConfig()) -> dict[str, np.ndarray]:
    """Everything a training item needs about its keypoints.

    Returns a dict: ``keypoints_px`` (K, 2) float32 (NaN where behind the camera),
    ``visible`` (K,) bool, ``disk_complete`` (K,) bool and ``target``
    (K + 1, H/stride, W/stride) float32.
    """
    points_px, visible = project_keypoints(camera, grid, image_size)
    target, complete = draw_targets(points_px, visible, image_size, grid.n_channels,
                                    config.radius_hm, config.stride)
    return {"keypoints_px": points_px.astype(np.float32), "visible": visible,
            "disk_complete": complete, "target": target}


def disk_centre_of_mass_px(target: np.ndarray, stride: int = HEATMAP_STRIDE) -> np.ndarray:
    """(C - 1, 2) centre of mass of each keypoint channel in input pixels (NaN if empty).

    The inverse of the target drawing, for tests and decoders of ground truth.
    """
    target = as_array(target, (None, None, None), "target")
    maps = target[:-1]
    mass = maps.sum(axis=(1, 2))
    h, w = maps.shape[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        x = (maps.sum(axis=1) * np.arange(w)).sum(axis=1) / mass
        y = (maps.sum(axis=2) * np.arange(h)).sum(axis=1) / mass
    return heatmap_to_image_px(np.stack([x, y], axis=1), stride)
