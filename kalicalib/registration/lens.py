"""Radial lens distortion k1 from the painted lines: the plumb-line constraint with the court.

A pinhole maps straight court lines to straight image lines and the court's shape to one
homography; barrel distortion (k1 < 0, the real broadcast cameras have k1 ≈ −0.05 … −0.12)
bends the lines and squeezes the image edges toward the centre. Along every marking in view,
the ridge of the painted line is searched near its pinhole projection; then the homography
and k1 are fitted together to the point-to-line distances of the ridges (soft-L1, MINPACK
through :func:`.linefit.soft_l1_fit`): the lines must be straight (Brown 1971's plumb-line
constraint) *and* where the court model puts them, which pins k1 down even where the lines
bend by less than a pixel. The distortion centre is the principal point,
k2 = k3 = p1 = p2 = 0 (OpenCV's model, :mod:`kalicalib.camera`). k1 is kept only when it
explains the ridges clearly better than the pinhole fit.

Only wide views are tried: with a long focal length (the challenge's zoomed crops) the
image corners lie within a normalised radius of ~0.3 and no k1 of the real range moves a
pixel measurably; k1 is then assumed 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import check_config
from ..homography import normalized_homography
from .linefit import denormalized, normalized, project, soft_l1_fit
from .refine import LineSearch

FIT_EVALUATIONS = 30  # each fit of the k1 test; the bench frames' converge within 13
SEARCH_SHARE = 2  # line samples searched per one the fit uses


@dataclass(frozen=True)
class LensConfig:
    """Settings of the k1 estimate (pixel lengths at 960 px wide).

    Attributes:
        enabled: estimate k1; False keeps k1 = 0.
        min_corner_radius: try only views whose image corners reach this normalised radius
            (|x| / f), i.e. wide enough for a lens to bend them.
        min_samples: fewest line samples that must find a ridge.
        search_px: ridge search half-length around the pinhole projection.
        min_gain: k1 is kept when the robust cost falls below ``1 − min_gain`` of the
            pinhole fit's. On hold-out renders the undistorted challenge crops gained 0–10 %
            (a k1 there only bends the metric), frames with the real cameras' k1 4–65 %.
        max_samples: the fit uses at most this many line samples, evenly spread.
        k1_bounds: accepted range of the estimate (a fit beyond it is refused):
            broadcast zooms at their wide end are barrel-distorted, the real cameras' k1 is
            −0.05 … −0.12; a pincushion or a k1 beyond −0.25 was, on the hold-out renders,
            a bad fit bending the lines to match.
    """

    enabled: bool = True
    min_corner_radius: float = 0.3
    min_samples: int = 60
    search_px: float = 6.0
    min_gain: float = 0.15
    max_samples: int = 200
    k1_bounds: tuple[float, float] = (-0.25, 0.05)

    def __post_init__(self):
        check_config([
            (self.min_samples >= 16, f"min_samples must be ≥ 16, got {self.min_samples}"),
            (self.search_px > 0, f"search_px must be positive, got {self.search_px}"),
            (self.k1_bounds[0] < 0 < self.k1_bounds[1],
             f"k1_bounds must contain 0, got {self.k1_bounds}"),
        ], "lens config")


@dataclass
class LensEstimate:
    """k1 (0 when not estimated), its standard error, the lines used, and why.

    ``H`` is the pinhole floor homography fitted together with k1 (undistorted pixels),
    None when k1 was not estimated.
    """

    k1: float
    std: float | None
    n_samples: int
    source: str
    H: np.ndarray | None = None

    def as_dict(self) -> dict:
        return {"value": float(self.k1), "source": self.source,
                "std": None if self.std is None else float(self.std),
                "samples": int(self.n_samples)}


def _soft_l1(r: np.ndarray) -> float:
    return float(np.sum(2.0 * (np.sqrt(1.0 + r * r) - 1.0)))


def _linearised_gain(r: np.ndarray, J: np.ndarray) -> float:
    """The misfit gain of k1 predicted by one reweighted Gauss–Newton step from the pinhole
    fit: the pinhole's 8 parameters alone against those and k1 (soft-L1 weights at ``r``)."""
    w = 1.0 / np.sqrt(np.sqrt(1.0 + r * r))  # √ of soft-L1's IRLS weight
    Q, R = np.linalg.qr(w[:, None] * J)
    c = Q.T @ (-w * r)
    if np.abs(np.diag(R)).min() <= 1e-12 * np.abs(R).max():
        return 0.0  # the lines do not determine the 9 parameters: no gain to predict
    out = []
    for k in (8, 9):  # the pinhole's 8 columns are the leading block of the same QR
        step = np.linalg.solve(R[:k, :k], c[:k])
        out.append(_soft_l1(r + J[:, :k] @ step))
    return 1.0 - out[1] / max(out[0], 1e-12)


def _remembered(fn: Callable[[np.ndarray], np.ndarray], size: int = 4):
    """``fn`` of a parameter vector, its last ``size`` answers kept (they are pure)."""
    kept: dict[bytes, np.ndarray] = {}

    def remembered(params: np.ndarray) -> np.ndarray:
        key = np.asarray(params, float).tobytes()
        if key not in kept:
            if len(kept) >= size:
                kept.pop(next(iter(kept)))
            kept[key] = fn(params)
        return kept[key]

    return remembered


def estimate_k1(search: LineSearch, H: np.ndarray, K: np.ndarray,
                config: LensConfig = LensConfig()) -> LensEstimate:
    """k1 of the image ``search`` looks at, and the pinhole homography fitted with it.

    Args:
        search: the image's ridge search.
        H: (3, 3) court cm → image px homography fitted to the distorted image.
        K: (3, 3) the intrinsics (focal length, principal point) to normalise with.
    """
    scale = search.scale
    wd, ht = search.size
    f, pp = float(K[0, 0]), K[:2, 2]
    corners = np.array([[0, 0], [wd - 1, 0], [0, ht - 1], [wd - 1, ht - 1]], float)
    reach = float(np.max(np.linalg.norm(corners - pp, axis=1)) / f)
    if reach < config.min_corner_radius:
        return LensEstimate(0.0, None, 0, (
            f"assumed: 0 (a narrow view: the corners reach a normalised radius of {reach:.2f}, "
            f"below {config.min_corner_radius}; no real lens bends it measurably)"))
    idx, points, normals, half = search.visible(H, (config.search_px + 2) * scale)
    spread = np.linspace(0, len(idx) - 1, min(len(idx), int(SEARCH_SHARE * config.max_samples))
                         ).astype(int)
    idx, points, normals, half = idx[spread], points[spread], normals[spread], half[spread]
    offsets, contrast = search.ridges(points, normals, half, config.search_px * scale)
    found = contrast >= search.config.min_contrast
    if found.sum() < config.min_samples:
        return LensEstimate(0.0, None, int(found.sum()), (
            f"assumed: 0 (only {int(found.sum())} line samples found a painted line; "
            f"{config.min_samples} needed)"))
    keep = np.flatnonzero(found)
    keep = keep[np.linspace(0, len(keep) - 1, min(len(keep), config.max_samples)).astype(int)]
    X = search.X[idx[keep]]
    q = points[keep] + offsets[keep, None] * normals[keep]
    n = normals[keep]
    Tc, Ti, Xn, _, h0 = normalized(H, X, q)
    if h0 is None:
        return LensEstimate(0.0, None, int(found.sum()),
                            "assumed: 0 (the homography sends the lines to infinity)")
    Ti_inv = np.linalg.inv(Ti)

    s_img = Ti_inv[0, 0]  # the image normaliser is a similarity: a scale and a shift
    # one column at a time: the fits call back here a dozen times each
    (t0, t1), (p0, p1) = Ti_inv[:2, 2], pp
    q0, q1, n0, n1 = (np.ascontiguousarray(c) for c in (q[:, 0], q[:, 1], n[:, 0], n[:, 1]))
    Xn0, Xn1 = Xn[:, 0], Xn[:, 1]
    # remembered: the solver asks for the residuals and the Jacobian at one point, and both
    # fits start where the linearised test looked

    @_remembered
    def normalised(h: np.ndarray):
        """The pinhole projection (u, v, w) of the 8 parameters ``h``, its normalised image
        coordinates (x0, x1) and r² (the residuals and the Jacobian at one point share it)."""
        u, v, w = project(h, Xn)
        x0, x1 = (s_img * u + t0 - p0) / f, (s_img * v + t1 - p1) / f
        return u, v, w, x0, x1, x0 * x0 + x1 * x1

    @_remembered
    def residuals(params: np.ndarray) -> np.ndarray:
        _, _, _, x0, x1, r2 = normalised(params[:8])
        g = 1.0 + params[8] * r2
        return ((f * x0 * g + p0 - q0) * n0 + (f * x1 * g + p1 - q1) * n1) / scale

    @_remembered
    def jacobian(params: np.ndarray) -> np.ndarray:
        u, v, w, x0, x1, r2 = normalised(params[:8])
        k1 = params[8]
        g, across = 1.0 + k1 * r2, x0 * n0 + x1 * n1
        # d(distorted)/d(pinhole px) = (1 + k1 r²) I + 2 k1 x xᵀ; its normal component
        m0, m1 = g * n0 + 2.0 * k1 * x0 * across, g * n1 + 2.0 * k1 * x1 * across
        # the chain rule through linefit.point_jacobians's ∂u, ∂v, column by column
        x, y, inv = Xn0 / w, Xn1 / w, 1.0 / w
        J = np.empty((len(Xn), 9))
        J[:, :8] = s_img * np.column_stack([
            m0 * x, m0 * y, m0 * inv, m1 * x, m1 * y, m1 * inv,
            m0 * (-u * x) + m1 * (-v * x), m0 * (-u * y) + m1 * (-v * y)]) / scale
        J[:, 8] = f * r2 * across / scale
        return J

    def fit(k1_free: bool) -> np.ndarray:
        """The 9 parameters of the robust fit, k1 held at 0 or free; both fits run to
        convergence on one budget, so their costs compare the models, not the solver."""
        if not k1_free:  # the pinhole: 8 unbounded parameters
            h = soft_l1_fit(lambda h: residuals(np.r_[h, 0.0]),
                            lambda h: jacobian(np.r_[h, 0.0])[:, :8], h0, 1.0, FIT_EVALUATIONS)
            return np.r_[h, 0.0]
        # unbounded (quicker); a k1 outside ``k1_bounds`` is refused below
        return soft_l1_fit(residuals, jacobian, np.r_[h0, 0.0], 1.0, FIT_EVALUATIONS)

    predicted = _linearised_gain(residuals(np.r_[h0, 0.0]), jacobian(np.r_[h0, 0.0]))
    if predicted < config.min_gain / 2:  # the two fits below cost a few ms: skip hopeless ones
        return LensEstimate(0.0, None, int(found.sum()), (
            f"assumed: 0 (a linearised fit says k1 would lower the line misfit by only "
            f"{100 * max(predicted, 0.0):.0f} %)"))
    pinhole, lens = fit(False), fit(True)
    k1 = float(lens[8])
    r = residuals(lens)
    gain = 1.0 - _soft_l1(r) / max(_soft_l1(residuals(pinhole)), 1e-12)
    outside = not config.k1_bounds[0] < k1 < config.k1_bounds[1]
    if gain < config.min_gain or outside:
        return LensEstimate(0.0, None, int(found.sum()), (
            f"assumed: 0 (k1 = {k1:.3f} lowers the line misfit by only {100 * gain:.0f} %)"
            if not outside else f"assumed: 0 (the fit's k1 = {k1:.3f} is outside "
                                f"{config.k1_bounds})"))
    w = 1.0 / np.sqrt(np.sqrt(1.0 + r * r))  # soft-L1's IRLS weights, as in the gain above
    J, rw = w[:, None] * jacobian(lens), w * r
    dof = max(len(r) - 9, 1)
    try:
        cov = np.linalg.inv(J.T @ J) * float(rw @ rw) / dof
        std = float(np.sqrt(cov[8, 8]))
    except np.linalg.LinAlgError:
        std = None
    H_u = denormalized(lens[:8], Tc, Ti)
    return LensEstimate(k1, std, int(found.sum()), (
        f"estimated: the painted lines, straight and where the court puts them "
        f"({int(found.sum())} samples; misfit −{100 * gain:.0f} % against no lens)"),
        normalized_homography(H_u))
