"""The heatmaps' likelihood of a camera: the training loss read backwards.

The network classifies every heatmap cell into one of the keypoints or the background and is
trained with the per-cell cross-entropy against disk targets (:mod:`kalicalib.datasets.targets`):
a camera implies targets — a disk of radius ``r`` cells around each keypoint it projects inside
the heatmap, in front of it — and the softmax heatmaps ``p`` give those targets the
log-probability ``Σ_cells Σ_c T_c log p_c``. Against the all-background target the difference is

    log-likelihood ratio = Σ_k Σ_{cells in disk_k} (log p_k − log p_background),

because a cell of disk k trades ``log p_background`` for ``log p_k`` and every other cell is
background in both. So with ``D_k = log p_k − log p_background`` convolved with the disk
(one convolution per channel, once per frame, :class:`LikelihoodMaps`) the score of a camera
is the sum of ``D_k ∗ disk`` at its projected keypoints — exactly the training loss's
likelihood ratio when each projection sits on a cell centre and no two disks overlap (the
targets give a shared cell to the nearer keypoint; the score counts it for both), read
bilinearly between cell centres.

Every hypothesis — a RANSAC fit, a dictionary camera, a mirrored reading — is judged by this
one number; several networks' scores add (a product of experts). It is made robust twice:
probabilities are floored at ``PROB_FLOOR`` (one confidently wrong cell costs at most
``log(1/PROB_FLOOR)``) and each keypoint's term at ``KEYPOINT_FLOOR`` (one wrong channel
cannot outvote the others); ``keypoint_floor=-inf`` gives the plain likelihood ratio.
Homographies are scored on the floor keypoints (the grid); the rims, off the floor, are not
placed by a homography and are left to the camera stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import resize_matrix
from ..court import KeypointGrid
from ..datasets.targets import PAPER_RADIUS_HM
from ..errors import InputError, as_array
from ..heatmaps import HEATMAP_STRIDE
from .compiled import compiled

PROB_FLOOR = 1e-6  # the smallest probability a cell is read with: bounds one cell's say
# the least one keypoint can add: about what one confidently detected keypoint earns
# (21 disk cells × log(0.95 / 0.05)), so one channel the network got wrong cannot veto a
# camera the other channels support — a robust likelihood (a keypoint is an outlier with a
# small prior probability), and what lets experts that fail on different channels agree
KEYPOINT_FLOOR = -60.0
SOFT_MIN_SIGMA_HM = 1.0  # a blur is done on cells coarse enough that it spans at least this
SCORE_CHUNK = 512  # homographies scored per block: a block's arrays fit in a core's cache


def disk_kernel(radius_hm: float = PAPER_RADIUS_HM) -> np.ndarray:
    """(2r+1, 2r+1) float32: 1 on the cells whose centres lie within ``radius_hm`` of the
    centre cell — the target disk of a keypoint on a cell centre."""
    r = int(np.ceil(radius_hm))
    d = np.arange(-r, r + 1)
    return ((d[:, None] ** 2 + d[None, :] ** 2) <= radius_hm ** 2).astype(np.float32)


def heatmap_from_image(image_size, input_size, stride: int = HEATMAP_STRIDE) -> np.ndarray:
    """(3, 3) affine map: pixels of the original (W, H) image → heatmap cells of a network
    whose input is ``input_size`` (resize as :func:`kalicalib.views.resize_image`, then
    :func:`kalicalib.heatmaps.image_to_heatmap_px`)."""
    to_hm = np.array([[1 / stride, 0, -(stride - 1) / (2 * stride)],
                      [0, 1 / stride, -(stride - 1) / (2 * stride)], [0, 0, 1.0]])
    return to_hm @ resize_matrix(tuple(image_size), tuple(input_size))


@dataclass
class LikelihoodMaps:
    """One network's disk-integrated log-likelihood-ratio maps of one image.

    Attributes:
        maps: (K, h, w) float32, ``(log p_k − log p_background) ∗ disk`` per keypoint channel.
        input_size: (W, H) of the network input the heatmaps belong to.
        stride: input pixels per heatmap cell.
    """

    maps: np.ndarray
    input_size: tuple[int, int]
    stride: int = HEATMAP_STRIDE
    probs: np.ndarray | None = None  # (C, h, w) the softmax heatmaps, background last

    @classmethod
    def from_probs(cls, probs, n_keypoints: int, radius_hm: float = PAPER_RADIUS_HM,
                   stride: int = HEATMAP_STRIDE) -> "LikelihoodMaps":
        """From (C, h, w) softmax heatmaps (background last, C ≥ ``n_keypoints`` + 1)."""
        p = as_array(probs, (None, None, None), "heatmaps", dtype=np.float32)
        if p.shape[0] < n_keypoints + 1:
            raise InputError(f"heatmaps: {p.shape[0]} channels, need {n_keypoints} + 1")
        # cv2.log (on 2-D views: OpenCV reads a last axis as channels): within 1e-6 of
        # numpy's, in half its time
        h, w = p.shape[1:]
        ratio = np.maximum(p[:n_keypoints], PROB_FLOOR).reshape(-1, w)  # a copy, then in place
        cv2.log(ratio, dst=ratio)
        ratio = ratio.reshape(n_keypoints, h, w)
        ratio -= cv2.log(np.maximum(p[-1], PROB_FLOOR))
        kernel = disk_kernel(radius_hm)
        maps = np.empty_like(ratio)
        for k in range(n_keypoints):  # zero outside the heatmap: those cells do not exist
            cv2.filter2D(ratio[k], -1, kernel, dst=maps[k], borderType=cv2.BORDER_CONSTANT)
        return cls(maps, (w * stride, h * stride), stride, p)

    def soft(self, sigma_hm: float) -> "LikelihoodMaps":
        """Each keypoint's probability blurred by a Gaussian of ``sigma_hm`` cells, as maps
        of the same layout: their sum at a camera's projections is a smooth count of the
        keypoints it hits, bounded below — what a coarse scan and a first climb from afar
        need, where the log-ratio is flat and negative. Kept, so a frame blurs once.

        A wide blur is computed on coarser cells: the probabilities averaged over f × f
        blocks (f the largest power of two ≤ ``sigma_hm / SOFT_MIN_SIGMA_HM`` that divides the heatmap), then
        blurred by the rest of the Gaussian — the same smooth maps, at ``stride`` × f, for
        a 1/f² of the work and of the memory each lookup reads."""
        cache = self.__dict__.setdefault("_soft", {})
        if sigma_hm not in cache:
            if self.probs is None:
                raise ValueError("soft maps need the probabilities (from_probs)")
            peak = 1.0 / (2 * np.pi * sigma_hm ** 2)  # a unit peak stays about 1
            h, w = self.probs.shape[1:]
            f = 1
            while 2 * f * SOFT_MIN_SIGMA_HM <= sigma_hm and h % (2 * f) == 0 and w % (2 * f) == 0:
                f *= 2
            # one blur of a (h, w, K) image: the same per-channel result, in one pass
            if "_channels_last" not in self.__dict__:
                self.__dict__["_channels_last"] = np.ascontiguousarray(
                    np.moveaxis(self.probs[:len(self.maps)], 0, -1))
            channels_last = self.__dict__["_channels_last"]
            if f > 1:  # a box of f cells has variance (f² − 1) / 12 cells²
                channels_last = cv2.resize(channels_last, (w // f, h // f),
                                           interpolation=cv2.INTER_AREA)
            rest = np.sqrt(sigma_hm ** 2 - (f * f - 1) / 12.0) / f
            maps = np.ascontiguousarray(
                np.moveaxis(cv2.GaussianBlur(channels_last, (0, 0), rest), -1, 0))
            cache[sigma_hm] = LikelihoodMaps(maps / peak, self.input_size, self.stride * f)
        return cache[sigma_hm]

    def ceiling(self, channels: int) -> float:
        """A bound above every value of the first ``channels`` maps (their maximum + 1), as
        the climbs' least-squares residuals need; kept."""
        kept = self.__dict__.setdefault("_ceilings", {})
        if channels not in kept:
            kept[channels] = float(self.maps[:channels].max()) + 1.0
        return kept[channels]

    @property
    def shape_hm(self) -> tuple[int, int]:
        """(w, h) of the heatmaps."""
        return self.maps.shape[2], self.maps.shape[1]

    def score_points(self, points_hm: np.ndarray, keypoints=None,
                     keypoint_floor: float = KEYPOINT_FLOOR) -> np.ndarray:
        """Scores of N hypotheses given their projections in heatmap cells.

        Args:
            points_hm: (N, M, 2) projected keypoints (x, y) in cells; NaN where a keypoint
                is behind the camera or not projected.
            keypoints: (M,) channel indices of the M keypoints (default 0 … M−1).
        Returns:
            (N,) float64: the sum over keypoints inside the heatmap of the bilinear map
            value, each at least ``keypoint_floor`` (a keypoint outside contributes 0, as
            it draws no target).
        """
        pts = np.asarray(points_hm, np.float32)
        ks = np.arange(pts.shape[1]) if keypoints is None else np.asarray(keypoints)
        x, y = self.lookup_coordinates(pts[..., 0].T, pts[..., 1].T, ks)
        return self.sum_lookups(x, y, keypoint_floor)

    def lookup_coordinates(self, x: np.ndarray, y: np.ndarray, keypoints: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """(M, N) cell coordinates of keypoints ``keypoints`` (M,) → the (M, N) float32
        coordinates :meth:`sum_lookups` reads, in the channels stacked top to bottom: a
        keypoint outside the heatmap (or NaN) points outside the stack and reads 0."""
        w, h = self.shape_hm
        x = np.array(x, np.float32, order="C")  # copies: clipped in place below
        y = np.array(y, np.float32, order="C")
        with np.errstate(invalid="ignore"):  # NaN compares False: outside
            outside = ~((x >= -0.5) & (x < w - 0.5) & (y >= -0.5) & (y < h - 0.5))
        # clamped to the cell centres: bilinear reads never cross into the next channel
        np.clip(x, 0, w - 1, out=x)
        np.clip(y, 0, h - 1, out=y)
        y += (np.asarray(keypoints, np.float32) * h)[:, None]
        np.copyto(x, -10.0, where=outside)
        np.copyto(y, -10.0, where=outside)
        return x, y

    def sum_lookups(self, xs: np.ndarray, ys: np.ndarray, keypoint_floor: float = -np.inf,
                    inside: np.ndarray | None = None, columns: np.ndarray | None = None
                    ) -> np.ndarray:
        """(M, N) stacked coordinates (:meth:`lookup_coordinates`) → (N,) summed bilinear
        reads (each at least ``keypoint_floor``), in one compiled pass (:func:`_sum_reads`).
        ``inside``: (M, N) bool, the reads that count (the others add 0); without it, the
        coordinates themselves say so (outside the stack). ``columns``: only these of the N
        hypotheses, in this order."""
        stacked = self.maps.reshape(-1, self.maps.shape[2])
        cols = (np.arange(xs.shape[1]) if columns is None
                else np.asarray(columns, np.int64))
        total = np.empty(len(cols), np.float64)
        mask = _NO_MASK if inside is None else np.ascontiguousarray(inside, np.bool_)
        _sum_reads(stacked, np.ascontiguousarray(xs, np.float32),
                   np.ascontiguousarray(ys, np.float32), float(keypoint_floor), mask,
                   inside is not None, cols, total)
        return total

    def score_homographies(self, H_court_to_image, grid: KeypointGrid, image_size,
                           keypoint_floor: float = KEYPOINT_FLOOR) -> np.ndarray:
        """(N,) scores of court→image homographies (pixels of the (W, H) original image),
        on the grid's floor keypoints; (3, 3) or (N, 3, 3). In front means a positive third
        coordinate with ``H[2, 2] > 0`` (:func:`project_floor`)."""
        H = np.asarray(H_court_to_image, np.float64).reshape(-1, 3, 3)
        to_cells = heatmap_from_image(image_size, self.input_size, self.stride)
        rows = np.tensordot(to_cells, H.transpose(1, 2, 0), axes=1)  # (3, 3, N): rows of G
        rows *= np.where(rows[2, 2] < 0, -1.0, 1.0)
        rows = rows.astype(np.float32)
        X = np.c_[grid.grid_points_cm, np.ones(grid.n_grid)].astype(np.float32)
        offsets = (np.arange(grid.n_grid, dtype=np.float32) * self.shape_hm[1])[:, None]
        total = np.empty(len(H), np.float64)
        for a in range(0, len(H), SCORE_CHUNK):  # blocks whose passes stay in the cache
            total[a:a + SCORE_CHUNK] = self._score_rows(X, rows[:, :, a:a + SCORE_CHUNK],
                                                        offsets, keypoint_floor)
        return total

    def _score_rows(self, X, rows, offsets, keypoint_floor) -> np.ndarray:
        """(M, 3) court points, (3, 3, n) heatmap-cell homographies → (n,) scores."""
        # (M, n): three small products straight into the lookups' layout; masks by
        # arithmetic, not masked assignment (several times slower on scattered masks)
        z = X @ rows[2]
        inside = z > 1e-9
        np.maximum(z, 1e-9, out=z)
        x = X @ rows[0]
        x /= z
        y = X @ rows[1]
        y /= z
        w, h = self.shape_hm
        inside &= x >= -0.5
        inside &= x < w - 0.5
        inside &= y >= -0.5
        inside &= y < h - 0.5
        np.clip(x, 0, w - 1, out=x)  # clamped to the cell centres, as lookup_coordinates
        np.clip(y, 0, h - 1, out=y)
        y += offsets
        return self.sum_lookups(x, y, keypoint_floor, inside)


_NO_MASK = np.ones((1, 1), np.bool_)


@compiled
def _sum_reads(stacked, xs, ys, floor, inside, use_inside, columns, out):
    """``out[n]`` = Σ_m of the bilinear read of ``stacked`` (rows, w) at (xs[m, c], ys[m, c]),
    c = ``columns[n]``, floored at ``floor`` and counted where ``inside[m, c]`` (when
    ``use_inside``); a read at a negative coordinate is 0 (outside the stack)."""
    rows, w = stacked.shape
    out[:] = 0.0
    for m in range(xs.shape[0]):
        for n in range(columns.shape[0]):
            c = columns[n]
            if use_inside and not inside[m, c]:
                continue
            x, y = xs[m, c], ys[m, c]
            value = 0.0
            if x >= 0.0 and y >= 0.0:
                x0, y0 = int(x), int(y)
                fx, fy = x - x0, y - y0
                x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, rows - 1)
                top = (1.0 - fx) * stacked[y0, x0] + fx * stacked[y0, x1]
                bottom = (1.0 - fx) * stacked[y1, x0] + fx * stacked[y1, x1]
                value = (1.0 - fy) * top + fy * bottom
            out[n] += max(value, floor)


def project_floor(H, points_cm: np.ndarray) -> np.ndarray:
    """(N, 3, 3) homographies × (M, 2) floor points → (N, M, 2), NaN behind the camera.

    "In front" is a positive third coordinate: homographies are scaled to ``H[2, 2] > 0``
    first (the court origin in front), as :func:`kalicalib.homography.normalized_homography`.
    """
    H = np.asarray(H, np.float64).reshape(-1, 3, 3)
    H = H * np.sign(H[:, 2:3, 2:3] + (H[:, 2:3, 2:3] == 0))
    X = np.c_[points_cm, np.ones(len(points_cm))]
    q = np.swapaxes(H @ X.T, 1, 2)  # (N, M, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = q[..., :2] / q[..., 2:3]
    out[q[..., 2] <= 1e-9] = np.nan
    return out


def pooled_score(experts: list[LikelihoodMaps], H_court_to_image, grid: KeypointGrid,
                 image_size) -> np.ndarray:
    """(N,) the sum of several networks' scores (a product of experts)."""
    return sum(e.score_homographies(H_court_to_image, grid, image_size) for e in experts)
