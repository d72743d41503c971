"""The official DeepSportRadar calibration metric, vectorised over images.

Six image points — (W, H), (W, H/2), (W/2, H), (W/2, H/2), (0, H), (0, H/2) — are mapped to
the floor with the predicted and the ground-truth floor homographies ``P[:, [0, 1, 3]]``.
Per image ``e = sqrt(Σ_i (dx_i² + dy_i²) / 18)``: the official code averages over 3 × 6
coordinates, the always-zero z rows included. The score is the mean of ``e`` in cm (the
challenge calls it "MSE"). A missing prediction scores as ``P = eye(3, 4)``, ``P[2, 3] = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

MISSING_P = np.eye(3, 4)
MISSING_P[2, 3] = 1.0


def metric_points_px(width: int = 960, height: int = 540) -> np.ndarray:
    """(6, 2) image points the official metric back-projects."""
    W, H = float(width), float(height)
    return np.array([[W, H], [W, H / 2], [W / 2, H], [W / 2, H / 2], [0, H], [0, H / 2]])


def floor_points_cm(P: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """Back-project image points to the floor through a batch of cameras.

    Args:
        P: (N, 3, 4) projection matrices.
        points_px: (M, 2) image points.
    Returns:
        (N, M, 2) floor points in cm; singular homographies or points at the horizon give
        non-finite values.
    """
    H = P[:, :, [0, 1, 3]]
    rhs = np.broadcast_to(np.column_stack([points_px, np.ones(len(points_px))]).T,
                          (len(P), 3, len(points_px)))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        singular = ~(np.abs(np.linalg.det(H)) >= 1e-300)
        H = np.where(singular[:, None, None], np.eye(3), H)
        X = np.linalg.solve(H, rhs)
        xy = X[:, :2] / X[:, 2:3]
        xy[singular] = np.nan
    return np.transpose(xy, (0, 2, 1))


def per_image_errors_cm(pred_P, gt_P, width: int = 960, height: int = 540) -> np.ndarray:
    """Official per-image error in cm.

    Args:
        pred_P: (N, 3, 4) predictions; NaN-filled rows, ``None`` entries and singular floor
            homographies are missing and scored as the official missing camera.
        gt_P: (N, 3, 4) ground truth.
    Returns:
        (N,) errors; a prediction whose homography is singular or maps a metric point to
        infinity gets ``inf``.
    """
    pred = _stack(pred_P, "predictions")
    gt = _stack(gt_P, "ground truth")
    if len(pred) != len(gt):
        raise InputError(f"predictions: {len(pred)} entries for {len(gt)} ground-truth images")
    pred[is_missing(pred)] = MISSING_P
    pred = _rescaled(pred)
    pts = metric_points_px(width, height)
    return _errors_cm(floor_points_cm(pred, pts) - floor_points_cm(gt, pts))


def _errors_cm(d: np.ndarray) -> np.ndarray:
    """The official error of floor-point differences d (..., 6, 2) cm: the root mean square
    over 3 × 6 coordinates (the always-zero z rows included); non-finite → inf."""
    with np.errstate(invalid="ignore"):
        err = np.sqrt(np.sum(d ** 2, axis=(-2, -1)) / 18.0)
    return np.where(np.isfinite(err), err, np.inf)


def pairwise_errors_cm(P: np.ndarray, width: int = 960, height: int = 540) -> np.ndarray:
    """(N, N) official error between every two of N cameras P (N, 3, 4), each taken once as
    the prediction and once as the truth (the error is symmetric); non-finite → inf."""
    F = floor_points_cm(np.asarray(P, float), metric_points_px(width, height))
    return _errors_cm(F[:, None] - F[None, :])


def is_missing(pred_P) -> np.ndarray:
    """(N,) mask of predictions scored as missing, one rule for every unusable ``P``: an
    entry that is not finite, or a floor homography ``P[:, [0, 1, 3]]`` that is singular —
    ``|det| < 1e-300`` once ``P`` is scaled to a largest entry of 1 (a camera is defined up
    to scale, so extreme but finite entries neither overflow nor escape the rule)."""
    pred = _stack(pred_P, "predictions")
    finite = np.all(np.isfinite(pred.reshape(len(pred), -1)), axis=1)
    scale = np.abs(np.where(finite[:, None, None], pred, 0.0)).max(axis=(1, 2))
    H = np.where((scale > 0)[:, None, None], pred, 0.0)[:, :, [0, 1, 3]] / \
        np.where(scale > 0, scale, 1.0)[:, None, None]
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        det = np.abs(np.linalg.det(H))
    return ~finite | ~(det >= 1e-300)


def _rescaled(P: np.ndarray) -> np.ndarray:
    """``P`` (N, 3, 4) with each matrix whose largest entry lies outside [1e-100, 1e100]
    scaled to a largest entry of 1 (the same camera; the others untouched, bit for bit)."""
    scale = np.abs(P).max(axis=(1, 2))
    extreme = (scale > 0) & ((scale < 1e-100) | (scale > 1e100))
    P = P.copy()
    P[extreme] /= scale[extreme][:, None, None]
    return P


def _stack(cameras, what: str) -> np.ndarray:
    rows = [np.full((3, 4), np.nan) if p is None else np.asarray(p, float).reshape(3, 4)
            for p in cameras] if isinstance(cameras, (list, tuple)) else cameras
    array = np.array(rows, dtype=float)
    if array.ndim != 3 or array.shape[1:] != (3, 4):
        raise InputError(f"{what}: expected (N, 3, 4) projection matrices, got {array.shape}")
    return array


@dataclass(frozen=True)
class MetricSummary:
    """What ``kalicalib evaluate`` reports; errors in cm."""

    mse_cm: float
    median_cm: float
    under_50: float
    under_100: float
    missing: int
    n: int

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("mse_cm", "median_cm", "under_50", "under_100",
                                              "missing", "n")}


def summarize(errors_cm: np.ndarray, missing: int) -> MetricSummary:
    errors = np.asarray(errors_cm, float)
    if errors.size == 0:
        raise InputError("ground truth: no images to score")
    return MetricSummary(
        mse_cm=float(np.mean(errors)),
        median_cm=float(np.median(errors)),
        under_50=float(np.mean(errors < 50)),
        under_100=float(np.mean(errors < 100)),
        missing=int(missing),
        n=int(errors.size),
    )


SAME_CM = 0.5  # two errors of one frame closer than this count as a tie


@dataclass(frozen=True)
class PairedComparison:
    """Two predictions of the same frames: the mean of their per-frame error differences
    (first − second, cm) with its 95 % bootstrap interval, and how many frames each wins."""

    mean_difference_cm: float
    ci95_cm: tuple[float, float] | None  # None when an error is infinite
    better: int  # frames where the first is lower by more than SAME_CM
    worse: int
    n: int

    def as_dict(self) -> dict:
        return {"mean_difference_cm": self.mean_difference_cm,
                "ci95_cm": None if self.ci95_cm is None else list(self.ci95_cm),
                "better": self.better, "worse": self.worse, "n": self.n}


def compare_paired(errors_cm, other_cm, resamples: int = 10000,
                   seed: int = 0) -> PairedComparison:
    """Paired comparison of per-frame errors (N,) of two predictions of the same N frames.

    The means of this metric hang on a few frames whose error swings between ~1 and several
    hundred cm, so a difference of means needs its interval: a paired percentile bootstrap
    over frames (``resamples`` draws, seeded; a few lines of numpy rather than a
    ``scipy.stats`` import for every command that scores).
    """
    a, b = np.asarray(errors_cm, float), np.asarray(other_cm, float)
    if a.ndim != 1 or a.shape != b.shape or a.size < 2:
        raise InputError(f"compare: need two (N,) error arrays of the same N ≥ 2, got "
                         f"{a.shape} and {b.shape}")
    d = a - b
    ci = None
    if np.all(np.isfinite(d)):
        rng = np.random.default_rng(seed)
        means = np.concatenate([d[rng.integers(0, d.size, (min(1000, resamples - k), d.size))]
                                .mean(axis=1) for k in range(0, resamples, 1000)])
        low, high = np.percentile(means, [2.5, 97.5])
        ci = (float(low), float(high))
    with np.errstate(invalid="ignore"):
        return PairedComparison(float(np.mean(d)), ci, int(np.sum(d < -SAME_CM)),
                                int(np.sum(d > SAME_CM)), int(a.size))
