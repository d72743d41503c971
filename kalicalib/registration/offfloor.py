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
        self._front = np.sign(base[:, 2]).mean()  # the floor's side of the camera, > 0 or < 0
        self._at_near = None  # (near_t, (u, v) (1, N) px): the scan's start asks for it first
        if near_t is not None:
            wd, ht = search.size
            u, v = self._project(X, base, [near_t])
            near = (u[0] > -wd / 2) & (u[0] < 1.5 * wd) & (v[0] > -ht / 2) & (v[0] < 1.5 * ht)
            kept = (np.bincount(part[near], minlength=part[-1] + 1) > 0)[part]
            X, width, part, base = (a[kept] for a in (X, width, part, base))
            self._at_near = (float(near_t), (u[:, kept], v[:, kept]))
            self._front = np.sign(base[:, 2]).mean() if len(base) else 1.0
        self.X, self.width_cm = X, width
        # the last sample of each polyline (its successor is another polyline)
        self._ends = (np.flatnonzero(np.append(part[1:] != part[:-1], True)) if len(part)
                      else np.zeros(0, int))
        self._base = base  # H (x, y, 1): the part of every member's projection the floor fixes

    def project(self, ts) -> np.ndarray:
        """(T, N, 2) px of the samples for the members at ``ts``; NaN behind the camera."""
        return np.stack(self._planes(ts), axis=2)

    def _planes(self, ts) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project` as its (T, N) u and v planes (what the sampling reads; read only)."""
        if self._at_near is not None and np.shape(ts) == (1,) and ts[0] == self._at_near[0]:
            return self._at_near[1]
        return self._project(self.X, self._base, ts)

    def _project(self, X: np.ndarray, base: np.ndarray, ts) -> tuple[np.ndarray, np.ndarray]:
        q = self.family.z_columns(np.asarray(ts, float))
        z = X[None, :, 2]
        h = [base[None, :, c] + z * q[:, c:c + 1] for c in range(3)]
        front = h[2] * self._front > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = (np.where(front, h[c] / h[2], np.nan) for c in (0, 1))
        if self.k1:
            K = self.family.intrinsics(ts)
            f, pu, pv = K[:, 0, 0][:, None], K[:, 0, 2][:, None], K[:, 1, 2][:, None]
            x, y = (u - pu) / f, (v - pv) / f
            g = 1 + self.k1 * (x * x + y * y)
            u, v = f * x * g + pu, f * y * g + pv
        return u, v

    def _in_view(self, uv: tuple[np.ndarray, np.ndarray], margin: float):
        """Which samples of members, their (T, N) u and v planes px, are in view → (mask
        (T, N), (u, v, steps u, steps v, step lengths, half widths), each (T, N))."""
        u, v = uv
        ends = self._ends
        steps = []
        for c in (u, v):  # to the next sample; at a polyline's end (the last is one), backward
            step = np.empty_like(c)
            np.subtract(c[:, 1:], c[:, :-1], out=step[:, :-1])
            step[:, ends] = c[:, ends] - c[:, ends - 1]
            steps.append(step)
        su, sv = steps
        length = np.sqrt(su * su + sv * sv)
        wd, ht = self.search.size
        # NaN (behind the camera) fails every comparison; nothing here divides by zero
        half = 0.5 * self.width_cm[None] * length / STEP_CM  # samples ≤ STEP_CM apart
        keep = (length > 1e-6) & (half > 0.25) & (half < 12 * self.search.scale)
        keep &= (u > margin) & (u < wd - 1 - margin)
        keep &= (v > margin) & (v < ht - 1 - margin)
        return keep, (u, v, su, sv, length, half)

    @staticmethod
    def _gathered(planes, mask: np.ndarray):
        """(points (M, 2) px, unit normals (M, 2), half widths (M,)) of the samples in
        ``mask`` (T, N), member by member."""
        u, v, su, sv, length, half = planes
        kept = length[mask]
        normals = np.column_stack([-(sv[mask] / kept), su[mask] / kept])
        return np.column_stack([u[mask], v[mask]]), normals, half[mask]

    def scores(self, ts, every: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(T,) share of in-view samples on a ridge and (T,) samples in view, per member;
        ``every`` > 1 looks at every n-th sample only (a quicker coarse score). Fewer than
        ``MIN_SAMPLES`` in view (of all samples) scores 0 with 0 samples."""
        if len(self.X) == 0:
            return np.zeros(len(ts)), np.zeros(len(ts), int)
        radius = self.search.config.score_radius_px * self.search.scale
        keep, planes = self._in_view(self._planes(ts), radius + 20 * self.search.scale)
        counts = keep.sum(axis=1)
        enough = counts >= MIN_SAMPLES
        score = np.zeros(len(counts))
        sub = keep & enough[:, None]
        sub[:, np.arange(keep.shape[1]) % every != 0] = False
        if not sub.any():
            return score, np.where(enough, counts, 0)
        contrast = self.search.contrasts(*self._gathered(planes, sub), radius)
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
        keep, planes = self._in_view((uv[None, :, 0], uv[None, :, 1]),
                                     radius_px + 20 * search.scale)
        points, normals, halves = self._gathered(planes, keep)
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
