"""Image evidence off the floor: how well a camera's backboards and rims lie on the image.

The floor fixes all but one parameter of the camera (:class:`~kalicalib.homography.PlanarCameras`);
what is above the floor decides the last. The painted frame of each backboard (its outline
and the target rectangle above the ring, 5 cm wide) and the orange ring are thin ridges like
the court lines, so the same ridge search (:class:`~kalicalib.registration.refine.LineSearch`)
scores them: the share of in-view samples with a ridge within ``score_radius_px``.
:class:`OffFloor` scores many members of the family at once, then aligns the best one.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..court import FIBA, CourtSpec, backboards_cm, densify, rims_cm
from .refine import LineSearch

TARGET_BOX_CM = (59.0, 45.0)  # FIBA inner rectangle: width, height; lower edge at the rim
RIM_TUBE_CM = 2.0
MIN_SAMPLES = 16
CONVERGED_PX = 0.01  # align(): a step moving the samples less than this ends it
STEP_CM = 4.0


@lru_cache(maxsize=4)
def offfloor_samples_cm(court: CourtSpec = FIBA, step_cm: float = STEP_CM
                        ) -> tuple[tuple[np.ndarray, float], ...]:
    """((N, 3) world points, line width cm) of each backboard outline, target box and rim."""
    out = []
    for name, board in backboards_cm(court).items():
        x, y_mid = board[0, 0], court.width_cm / 2
        bottom = -court.rim_height_cm
        w, h = TARGET_BOX_CM[0] / 2, TARGET_BOX_CM[1]
        box = np.array([[x, y_mid - w, bottom], [x, y_mid + w, bottom],
                        [x, y_mid + w, bottom - h], [x, y_mid - w, bottom - h],
                        [x, y_mid - w, bottom]])
        out += [(densify(board, step_cm), court.line_width_cm),
                (densify(box, step_cm), court.line_width_cm)]
    out += [(densify(ring, step_cm), RIM_TUBE_CM) for ring in rims_cm(court).values()]
    return tuple(out)


@lru_cache(maxsize=4)
def _stacked(court: CourtSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`offfloor_samples_cm` as (N, 3) points, (N,) line widths cm, (N,) polyline ids."""
    parts = offfloor_samples_cm(court)
    return (np.concatenate([p for p, _ in parts]),
            np.concatenate([np.full(len(p), w) for p, w in parts]),
            np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(parts)]))


class OffFloor:
    """Scores and aligns the members of a camera family against the image's backboards.

    ``family`` is a :class:`~kalicalib.homography.PlanarCameras`; every member shares the
    floor, so a world point projects as ``H (x, y, 1) + z q(t)`` and many members are
    scored in one vectorised pass. ``k1`` bends the projections as the lens does.
    """

    def __init__(self, search: LineSearch, family, k1: float = 0.0, near_t: float | None = None):
        """``near_t``: keep only the structures within half an image of the view of that
        member (the others stay out of view for every plausible member)."""
        self.search, self.family, self.k1 = search, family, float(k1)
        X, width, part = _stacked(search.court)
        base = np.column_stack([X[:, :2], np.ones(len(X))]) @ family.H.T
        self._at_near = None  # (near_t, (1, N, 2) px): the scan's start asks for it first
        if near_t is not None:
            wd, ht = search.size
            q = self._project(X, base, [near_t])[0]
            near = (q[:, 0] > -wd / 2) & (q[:, 0] < 1.5 * wd) & (q[:, 1] > -ht / 2) & (
                q[:, 1] < 1.5 * ht)
            kept = (np.bincount(part[near], minlength=part[-1] + 1) > 0)[part]
            X, width, part, base = (a[kept] for a in (X, width, part, base))
            self._at_near = (float(near_t), q[kept][None])
        self.X, self.width_cm = X, width
        # the last sample of each polyline (its successor is another polyline)
        self._ends = (np.flatnonzero(np.append(part[1:] != part[:-1], True)) if len(part)
                      else np.zeros(0, int))
        self._base = base  # H (x, y, 1): the part of every member's projection the floor fixes

    def project(self, ts) -> np.ndarray:
        """(T, N, 2) px of the samples for the members at ``ts``; NaN behind the camera."""
        if self._at_near is not None and np.shape(ts) == (1,) and ts[0] == self._at_near[0]:
            return self._at_near[1].copy()
        return self._project(self.X, self._base, ts)

    def _project(self, X: np.ndarray, base: np.ndarray, ts) -> np.ndarray:
        ts = np.asarray(ts, float)
        h = base[None] + X[None, :, 2:3] * self.family.z_columns(ts)[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.where((h[..., 2:3] * np.sign(base[:, 2:3]).mean()) > 0,
                          h[..., :2] / h[..., 2:3], np.nan)
        if self.k1:
            K = self.family.intrinsics(ts)
            f, pp = K[:, 0, 0][:, None, None], K[:, None, :2, 2]
            x = (uv - pp) / f
            uv = f * x * (1 + self.k1 * np.sum(x * x, axis=2, keepdims=True)) + pp
        return uv

    def _samples(self, uv: np.ndarray, margin: float):
        """In-view samples of members (T, N, 2) px → (mask (T, N), points (M, 2), unit
        normals (M, 2), half widths (M,)) of the kept samples, member by member."""
        step = np.diff(uv, axis=1, append=uv[:, -1:])
        ends = self._ends
        step[:, ends] = uv[:, ends] - uv[:, ends - 1]  # at a polyline's end, look backward
        length = np.sqrt(step[..., 0] * step[..., 0] + step[..., 1] * step[..., 1])
        wd, ht = self.search.size
        # NaN (behind the camera) fails every comparison; nothing here divides by zero
        half = 0.5 * self.width_cm[None] * length / STEP_CM  # samples ≤ STEP_CM apart
        keep = (length > 1e-6) & (half > 0.25) & (half < 12 * self.search.scale)
        keep &= (uv[..., 0] > margin) & (uv[..., 0] < wd - 1 - margin)
        keep &= (uv[..., 1] > margin) & (uv[..., 1] < ht - 1 - margin)
        t = step[keep] / length[keep][:, None]
        return keep, uv[keep], np.column_stack([-t[:, 1], t[:, 0]]), half[keep]

    def scores(self, ts, every: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(T,) share of in-view samples on a ridge and (T,) samples in view, per member;
        ``every`` > 1 looks at every n-th sample only (a quicker coarse score). Fewer than
        ``MIN_SAMPLES`` in view (of all samples) scores 0 with 0 samples."""
        if len(self.X) == 0:
            return np.zeros(len(ts)), np.zeros(len(ts), int)
        radius = self.search.config.score_radius_px * self.search.scale
        keep, points, normals, halves = self._samples(self.project(ts),
                                                      radius + 20 * self.search.scale)
        counts = keep.sum(axis=1)
        enough = counts >= MIN_SAMPLES
        score = np.zeros(len(counts))
        sub = keep & enough[:, None]
        sub[:, np.arange(keep.shape[1]) % every != 0] = False
        if not sub.any():
            return score, np.where(enough, counts, 0)
        pick = sub[keep]
        contrast = self.search.contrasts(points[pick], normals[pick], halves[pick], radius)
        member = np.nonzero(sub)[0]
        on = np.bincount(member, contrast >= self.search.config.min_contrast, len(counts))
        total = np.bincount(member, minlength=len(counts))
        score[total > 0] = on[total > 0] / total[total > 0]
        return score, np.where(enough, counts, 0)

    def ridge_targets(self, uv: np.ndarray, radius_px: float):
        """The ridges near the samples projected at ``uv`` (N, 2) px (NaN: behind the camera)
        → (indices into ``X`` (K,), ridge points (K, 2) px, unit normals (K, 2)) of the
        samples that found one within ±``radius_px``; None when fewer than ``MIN_SAMPLES``
        are in view or fewer than half of that found a ridge."""
        search = self.search
        keep, points, normals, halves = self._samples(uv[None], radius_px + 20 * search.scale)
        if len(points) < MIN_SAMPLES:
            return None
        offsets, contrast = search.ridges(points, normals, halves, radius_px)
        found = contrast >= search.config.min_contrast
        if found.sum() < MIN_SAMPLES // 2:
            return None
        return (np.flatnonzero(keep[0])[found],
                points[found] + offsets[found, None] * normals[found], normals[found])

    def align(self, t: float, radius_px: float = 3.0, iterations: int = 3
              ) -> tuple[float, float | None]:
        """Sub-pixel ``t``: Gauss–Newton on the ridge offsets of the in-view samples.

        Each round finds the ridge within ±``radius_px`` (at 960 wide) of every sample and
        moves ``t`` so the projections slide onto them (Huber-weighted). → (t, its standard
        error or None); the input ``t`` when too few samples find a ridge.
        """
        radius = radius_px * self.search.scale
        std = None
        for _ in range(iterations):
            dt = 1e-6 * max(abs(t), 1.0)
            uv = self.project([t, t + dt])
            found = self.ridge_targets(uv[0], radius)
            if found is None:
                return t, std
            index, targets, normals = found
            points = uv[0][index]
            slope = np.sum((uv[1][index] - points) * normals, axis=1) / dt
            o = np.sum((targets - points) * normals, axis=1)
            w = np.minimum(1.0, self.search.scale / np.maximum(np.abs(o - np.median(o)), 1e-9))
            denom = np.sum(w * slope * slope)
            if not np.isfinite(denom) or denom <= 0:
                return t, std
            step = float(np.sum(w * slope * o) / denom)
            residual = o - slope * step
            std = float(np.sqrt(np.sum(w * residual ** 2) / max(len(o) - 1, 1) / denom))
            t = t + step
            if np.median(np.abs(slope * step)) < CONVERGED_PX * self.search.scale:
                break  # the samples moved by less than a hundredth of a pixel
        return t, std
