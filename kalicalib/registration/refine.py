"""Line refinement: align the fitted homography with the painted court lines of the image.

The network's keypoints sit on a heatmap of 1/4 of its input (8 px per cell at 960 wide for
the bundled 480×272 model), so a keypoint fit is a few pixels off. The painted lines are
visible at full resolution: from the fitted homography, every court marking is sampled every
``step_cm`` on the floor and searched for along its image normal for a thin ridge — brighter
or darker than *both* sides at the line's own projected width, in any colour channel, so a
step edge such as the bottom of an advertising board does not answer (one compiled kernel,
:func:`_ridge_responses`, reads the image's channels bilinearly). The homography is then
refined by robust least squares (soft-L1, :func:`.linefit.soft_l1_fit`) on the
point-to-line distances of the found ridges, with the keypoints as a weak prior, coarse to
fine. The result is kept only when the alignment score — the share of visible line samples
that lie on a ridge — improves.

Pixel lengths are given at a 960 px wide image and scale with the image width. Lines are
taken as centred on the court model's polylines (within half a line width, 2.5 cm, of where
the rule books put them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..challenge import CHALLENGE_SIZE
from ..court import FIBA, CourtSpec, court_markings_cm
from ..errors import InputError, check_config
from ..homography import normalized_homography
from .compiled import compiled
from .linefit import LineTerms, denormalized, normalized


@dataclass(frozen=True)
class RefineConfig:
    """Settings of the line refinement (pixel lengths at 960 px wide).

    Attributes:
        step_cm: spacing of the line samples on the floor.
        radii_px: search half-lengths along the normals, one round each, coarse to fine.
        score_radius_px: a sample counts as aligned when a ridge lies this close.
        min_contrast: grey levels a ridge must stand above both of its sides.
        min_samples: fewest samples that must find a ridge, else refinement abstains.
        soft_px: scale of the soft-L1 loss (residuals beyond it count less and less).
        keypoint_weight: weight of a keypoint residual relative to a line residual.
        min_gain: the alignment score must rise by more than this for the result to be kept.
    """

    step_cm: float = 20.0
    radii_px: tuple[float, ...] = (12.0, 4.0)
    score_radius_px: float = 1.5
    min_contrast: float = 8.0
    min_samples: int = 24
    soft_px: float = 1.0
    keypoint_weight: float = 0.05
    min_gain: float = 0.0

    def __post_init__(self):
        check_config([
            (self.step_cm > 0, f"step_cm must be positive, got {self.step_cm}"),
            (len(self.radii_px) >= 1 and min(self.radii_px) > 0,
             f"radii_px must be positive lengths, got {self.radii_px}"),
            (self.min_samples >= 8, f"min_samples must be ≥ 8, got {self.min_samples}"),
            (self.min_contrast > 0, f"min_contrast must be positive, got {self.min_contrast}"),
        ], "refine config")


@dataclass
class Refinement:
    """What the line refinement did.

    ``H`` is the refined court→image homography when ``accepted``, else the input one;
    ``score_before``/``score_after`` are the alignment scores (share of visible line samples
    on a ridge); ``reason`` says why a result was not kept or why refinement abstained.
    """

    H: np.ndarray
    accepted: bool
    reason: str
    score_before: float
    score_after: float
    n_samples: int = 0
    n_found: int = 0
    rms_px: float = float("nan")
    rounds: list[dict] = field(default_factory=list)
    matches: tuple | None = field(default=None, repr=False)  # last round's line samples:
    # (court cm (M, 2), ridge px (M, 2), unit image normals (M, 2)), for the camera fit

    def as_dict(self) -> dict:
        return {"accepted": self.accepted, "reason": self.reason,
                "score_before": float(self.score_before), "score_after": float(self.score_after),
                "n_samples": int(self.n_samples), "n_found": int(self.n_found),
                "rms_px": float(self.rms_px) if np.isfinite(self.rms_px) else None}


@lru_cache(maxsize=8)
def line_samples_cm(court: CourtSpec = FIBA, step_cm: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """((M, 2) floor points, (M, 2) unit tangents) every ``step_cm`` along every marking."""
    points, tangents = [], []
    for poly in court_markings_cm(court).values():
        a, b = poly[:-1, :2], poly[1:, :2]
        lengths = np.linalg.norm(b - a, axis=1)
        for p, q, length in zip(a, b, lengths):
            if length < 1e-6:
                continue
            n = max(1, int(round(length / step_cm)))
            t = (np.arange(n) + 0.5) / n
            points.append(p + t[:, None] * (q - p))
            tangents.append(np.repeat(((q - p) / length)[None], n, axis=0))
    return np.concatenate(points), np.concatenate(tangents)


class LineSearch:
    """Ridge search along the normals of projected line samples in one image."""

    def __init__(self, image_bgr: np.ndarray, court: CourtSpec = FIBA,
                 config: RefineConfig = RefineConfig()):
        """``image_bgr``: (H, W), (H, W, 3) or (H, W, 4), uint8 or float (read as it is: the
        ridge kernel reads every channel bilinearly)."""
        image = np.asarray(image_bgr)
        if image.dtype not in (np.uint8, np.float32):
            image = image.astype(np.float32)
        self.channels = 1 if image.ndim == 2 else image.shape[-1]
        if image.ndim not in (2, 3) or self.channels not in (1, 3, 4):
            raise InputError(f"image: expected (H, W), (H, W, 3) or (H, W, 4), got shape "
                             f"{image.shape}")
        self.image = np.ascontiguousarray(image.reshape(*image.shape[:2], self.channels))
        self.size = (image.shape[1], image.shape[0])
        self.scale = self.size[0] / CHALLENGE_SIZE[0]
        self.court, self.config = court, config
        self.X, self.T = line_samples_cm(court, config.step_cm)
        self._x, self._y = (np.ascontiguousarray(c) for c in self.X.T)
        self._tx, self._ty = (np.ascontiguousarray(c) for c in self.T.T)

    def visible(self, H: np.ndarray, margin_px: float):
        """The samples in front of the camera and inside the image: (indices, points px,
        unit normals px, line half-width px)."""
        return self.visible_many(H[None], margin_px)[0]

    def visible_many(self, Hs: np.ndarray, margin_px: float) -> list[tuple]:
        """:meth:`visible` of each homography of ``Hs`` (k, 3, 3), computed together."""
        H = np.asarray(Hs, float).reshape(-1, 3, 3)
        x, y = self._x[None], self._y[None]
        w = H[:, 2, 0, None] * x + H[:, 2, 1, None] * y + H[:, 2, 2, None]
        # the side of the camera most samples are on is in front
        sign = np.where(np.count_nonzero(w > 0, axis=1) >= np.count_nonzero(w < 0, axis=1),
                        1.0, -1.0)[:, None]
        wd, ht = self.size
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (H[:, 0, 0, None] * x + H[:, 0, 1, None] * y + H[:, 0, 2, None]) / w
            v = (H[:, 1, 0, None] * x + H[:, 1, 1, None] * y + H[:, 1, 2, None]) / w
            # NaN and ±inf fail these comparisons
            ok = (w * sign > 0) & (u > margin_px) & (u < wd - 1 - margin_px)
            ok &= (v > margin_px) & (v < ht - 1 - margin_px)
        if len(H) == 1:  # one homography (the common call): its entries as scalars
            rows, idx = None, np.flatnonzero(ok[0])
            u, v, w, h = u[0, idx], v[0, idx], w[0, idx], H[0]
        else:
            rows, idx = np.nonzero(ok)
            u, v, w, h = u[rows, idx], v[rows, idx], w[rows, idx], H[rows]
        tx, ty = self._tx[idx], self._ty[idx]
        # d(u, v)/d(x, y) of the projection, applied to the line's tangent and normal
        j00, j01 = (h[..., 0, 0] - u * h[..., 2, 0]) / w, (h[..., 0, 1] - u * h[..., 2, 1]) / w
        j10, j11 = (h[..., 1, 0] - v * h[..., 2, 0]) / w, (h[..., 1, 1] - v * h[..., 2, 1]) / w
        tangent_u, tangent_v = j00 * tx + j01 * ty, j10 * tx + j11 * ty
        length = np.sqrt(tangent_u ** 2 + tangent_v ** 2)
        across = np.sqrt((j01 * tx - j00 * ty) ** 2 + (j11 * tx - j10 * ty) ** 2)
        half_width = 0.5 * self.court.line_width_cm * across
        keep = (length > 1e-9) & (half_width > 0.25) & (half_width < 12 * self.scale)
        normals = np.column_stack([-tangent_v, tangent_u])[keep] / length[keep, None]
        points = np.column_stack([u[keep], v[keep]])
        if rows is None:
            return [(idx[keep], points, normals, half_width[keep])]
        cut = np.cumsum(np.bincount(rows[keep], minlength=len(H)))[:-1]
        return list(zip(np.split(idx[keep], cut), np.split(points, cut), np.split(normals, cut),
                        np.split(half_width[keep], cut)))

    def ridges(self, points: np.ndarray, normals: np.ndarray, half_width: np.ndarray,
               radius_px: float) -> tuple[np.ndarray, np.ndarray]:
        """Best ridge offset along each normal within ±``radius_px`` → (offsets px, contrast).

        The response at offset s is, in the best channel and polarity, how far the value at s
        stands above (or below) the values one line width to either side — both sides, so a
        step edge scores zero — less half their difference, so the two sides must look alike.
        """
        if len(points) == 0:
            return np.zeros(0, np.float32), np.zeros(0, np.float32)
        offsets, step, best = self._responses(points, normals, half_width, radius_px)
        k = best.argmax(axis=1)
        rows = np.arange(len(k))
        contrast = best[rows, k]
        # sub-pixel peak: a parabola through the best offset and its neighbours
        inner = (k > 0) & (k < len(offsets) - 1)
        shift = np.zeros(len(k), np.float32)
        a, b, c = (best[rows[inner], k[inner] + d] for d in (-1, 0, 1))
        denom = a - 2 * b + c
        with np.errstate(divide="ignore", invalid="ignore"):
            shift[inner] = np.where(denom < 0, 0.5 * (a - c) / denom, 0.0)
        return offsets[k] + step * np.clip(shift, -0.5, 0.5), contrast

    def contrasts(self, points: np.ndarray, normals: np.ndarray, half_width: np.ndarray,
                  radius_px: float) -> np.ndarray:
        """The contrast of :meth:`ridges` alone (what a score needs), without the offsets."""
        if len(points) == 0:
            return np.zeros(0, np.float32)
        return self._responses(points, normals, half_width, radius_px)[2].max(axis=1)

    def _responses(self, points, normals, half_width, radius_px):
        """(offsets (O,), their step, (M, O) response in the best channel and polarity)."""
        step = 0.5 if radius_px <= 4 * self.scale else 1.0  # wide searches need less detail
        offsets = np.arange(-radius_px, radius_px + step / 2, step, dtype=np.float32)
        side = (half_width + 1.5 * max(self.scale, 0.5)).astype(np.float64)
        p, n = (np.asarray(a, np.float64) for a in (points, normals))
        best = np.empty((len(p), len(offsets)), np.float32)
        _ridge_responses(self.image, np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
                         np.ascontiguousarray(n[:, 0]), np.ascontiguousarray(n[:, 1]), side,
                         offsets.astype(np.float64), best)
        return offsets, step, best

    def score(self, H: np.ndarray, radius_px: float | None = None,
              every: int = 1) -> tuple[float, int]:
        """Alignment of ``H``: the share of visible samples with a ridge within
        ``radius_px`` (default ``score_radius_px``), and how many samples were visible;
        ``every`` > 1 looks at every n-th visible sample only (a quicker estimate)."""
        return self.scores([H], radius_px, every)[0]

    def scores(self, Hs, radius_px: float | None = None,
               every: int = 1) -> list[tuple[float, int]]:
        """:meth:`score` of each homography of ``Hs``, in one ridge search: a sample's
        ridge does not depend on the other samples, so the figures are the same."""
        radius = (radius_px or self.config.score_radius_px) * self.scale
        if len(Hs) == 0:
            return []
        counts, points, normals, half = [], [], [], []
        for idx, p, n, w in self.visible_many(np.stack(Hs), radius + 20 * self.scale):
            counts.append(len(idx))
            points.append(p[::every]), normals.append(n[::every]), half.append(w[::every])
        contrast = self.contrasts(np.concatenate(points), np.concatenate(normals),
                                  np.concatenate(half), radius)
        aligned = np.split(contrast >= self.config.min_contrast,
                           np.cumsum([len(p) for p in points])[:-1])
        return [(float(np.mean(a)) if n else 0.0, n) for a, n in zip(aligned, counts)]


GATE_PX = 2.0  # a line sample this far from the first fit sits out the second (at 960)


def refine_homography(image_bgr: np.ndarray, H, court: CourtSpec = FIBA,
                      keypoints_cm=None, keypoints_px=None,
                      config: RefineConfig = RefineConfig(),
                      search: LineSearch | None = None) -> Refinement:
    """Refine a court→image homography against the painted lines of ``image_bgr``.

    Args:
        image_bgr: (H, W, 3) uint8, the image the homography maps into.
        H: (3, 3) court cm → image px.
        keypoints_cm, keypoints_px: (K, 2) floor points and their detected pixels (e.g. the
            RANSAC inliers), a weak prior that keeps directions without lines in place.
        search: a :class:`LineSearch` of this image, court and config already built (one
            per image serves every refinement and score of it), else one is made.
    Returns:
        a :class:`Refinement`; its ``H`` is the input when the result was not kept.
    """
    H0 = normalized_homography(np.asarray(H, float))
    search = search or LineSearch(image_bgr, court, config)
    before, n_visible = search.score(H0)
    result = Refinement(H0, False, "", before, before, n_visible)
    if n_visible < config.min_samples:
        result.reason = f"refinement: only {n_visible} line samples in view"
        return result
    H1 = H0
    kp_cm = None if keypoints_cm is None else np.asarray(keypoints_cm, float).reshape(-1, 2)
    kp_px = None if keypoints_px is None else np.asarray(keypoints_px, float).reshape(-1, 2)
    for radius in config.radii_px:
        H1, info = _round(search, H1, radius * search.scale, kp_cm, kp_px)
        result.rounds.append(info)
        if H1 is None:
            result.reason = info["reason"]
            return result
    result.n_found, result.rms_px = result.rounds[-1]["found"], result.rounds[-1]["rms_px"]
    result.matches = result.rounds[-1].get("matches")
    for info in result.rounds:
        info.pop("matches", None)
    after, _ = search.score(H1)
    result.score_after = after
    if after <= before + config.min_gain:
        result.reason = (f"refinement: alignment {after:.3f} is not above the input's "
                         f"{before:.3f}; the input fit is kept")
        return result
    result.H, result.accepted = normalized_homography(H1), True
    return result


def _round(search: LineSearch, H: np.ndarray, radius: float, kp_cm, kp_px):
    """One search-and-fit round → (refined H or None, what happened)."""
    cfg = search.config
    idx, points, normals, half = search.visible(H, radius + 20 * search.scale)
    offsets, contrast = search.ridges(points, normals, half, radius)
    found = contrast >= cfg.min_contrast
    info = {"radius_px": float(radius), "visible": int(len(idx)), "found": int(found.sum()),
            "rms_px": float("nan"), "reason": ""}
    if found.sum() < cfg.min_samples:
        info["reason"] = (f"refinement: only {int(found.sum())} of {len(idx)} line samples "
                          f"found a painted line (at least {cfg.min_samples} needed)")
        return None, info
    X = search.X[idx[found]]
    target = points[found] + offsets[found, None] * normals[found]
    n = normals[found]
    # fit in normalised coordinates (H&Z §4.4): court and image points near unit scale
    Tc, Ti, Xn, qn, h0 = normalized(H, X, target)
    if h0 is None:
        info["reason"] = "refinement: the fitted homography sends the lines to infinity"
        return None, info
    s_img = 1.0 / Ti[0, 0]
    unit = s_img / search.scale  # normalised image units → px at 960 wide
    use_kp = kp_cm is not None and kp_px is not None and len(kp_cm) > 0
    if use_kp:
        Kn = kp_cm @ Tc[:2, :2].T + Tc[:2, 2]
        kn = kp_px @ Ti[:2, :2].T + Ti[:2, 2]
        kp_weight = np.sqrt(cfg.keypoint_weight / len(kp_cm)) * unit

    keep = np.ones(len(X), bool)  # the line samples in consensus with the fit
    terms = LineTerms(Xn, qn, n, unit)
    prior = None
    if use_kp:  # a keypoint is two line terms: its u along (1, 0) and its v along (0, 1)
        ones, zeros = np.ones(len(Kn)), np.zeros(len(Kn))
        prior = LineTerms(np.concatenate([Kn, Kn]), np.concatenate([kn, kn]),
                          np.column_stack([np.r_[ones, zeros], np.r_[zeros, ones]]), kp_weight)
    try:
        h, fitted = h0, terms
        for _ in range(2):  # fit; then refit on the samples that agree with that fit
            solved = fitted + prior if prior is not None else fitted
            h = solved.soft_l1_fit(h, cfg.soft_px, max_nfev=30)
            agree = np.abs(terms.residuals(h)) < GATE_PX
            if agree.sum() < cfg.min_samples or agree.all():
                break
            keep = agree
            fitted = terms.subset(keep)
        H_new = denormalized(h, Tc, Ti)
    except (np.linalg.LinAlgError, ValueError) as exc:
        info["reason"] = f"refinement: the fit failed ({exc})"
        return None, info
    if not np.all(np.isfinite(H_new)):
        info["reason"] = "refinement: the fit diverged"
        return None, info
    line_r = fitted.residuals(h)
    info["rms_px"] = float(np.sqrt(np.mean(np.minimum(line_r, 3 * cfg.soft_px) ** 2)))
    info["matches"] = (X[keep], target[keep], n[keep])
    return H_new, info


@compiled
def _corners(image, x, y):
    """The corners and weights of a bilinear read at (x, y) px, edges replicated."""
    h, w = image.shape[0], image.shape[1]
    xf, yf = np.floor(x), np.floor(y)
    x0, y0 = int(xf), int(yf)
    x1, y1 = min(max(x0 + 1, 0), w - 1), min(max(y0 + 1, 0), h - 1)
    x0, y0 = min(max(x0, 0), w - 1), min(max(y0, 0), h - 1)
    return x0, x1, y0, y1, x - xf, y - yf


@compiled
def _read(image, corners, c):
    """Channel ``c`` of ``image`` read bilinearly at ``corners`` (:func:`_corners`)."""
    x0, x1, y0, y1, fx, fy = corners
    top = (1.0 - fx) * image[y0, x0, c] + fx * image[y0, x1, c]
    bottom = (1.0 - fx) * image[y1, x0, c] + fx * image[y1, x1, c]
    return (1.0 - fy) * top + fy * bottom


@compiled
def _ridge_responses(image, px, py, nx, ny, side, offsets, out):
    """``out`` (M, O): at each sample i and offset s along its normal, the ridge response of
    :meth:`LineSearch.ridges` in the best channel and polarity — the value at s against the
    values ``side[i]`` to either side, bilinear reads with the edges replicated."""
    for i in range(px.shape[0]):
        ax, ay = side[i] * nx[i], side[i] * ny[i]
        for j in range(offsets.shape[0]):
            cx, cy = px[i] + offsets[j] * nx[i], py[i] + offsets[j] * ny[i]
            at = _corners(image, cx, cy)
            below = _corners(image, cx - ax, cy - ay)
            above = _corners(image, cx + ax, cy + ay)
            best = -np.inf
            for c in range(image.shape[2]):
                centre = _read(image, at, c)
                left, right = _read(image, below, c), _read(image, above, c)
                high, low = max(left, right), min(left, right)
                # bright: above both sides; dark: below both; less half the asymmetry
                best = max(best, max(centre - high, low - centre) - 0.5 * (high - low))
            out[i, j] = best
