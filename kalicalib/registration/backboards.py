"""The principal point from the backboards: the floor's camera family scanned for the member
whose backboards and rims lie on the image, then that member finished.

A floor homography leaves one parameter of the camera open
(:class:`~kalicalib.homography.PlanarCameras`: a line of principal points). :func:`scan`
scores members along it, coarse to fine, by how well their painted backboard frames and rims
lie on ridges of the image (:class:`.offfloor.OffFloor`); :func:`finish` takes the best one
to the end: with the floor's line samples (and no lens), one fit of the whole camera to them
and the backboards (:func:`.camerafit.fit_free`), else the member aligned sub-pixel
(:meth:`.offfloor.OffFloor.align`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..camera import Camera
from .camerafit import fit_free
from .offfloor import OffFloor

# the backboards' Gauss–Newton σ treat their ridge samples (4 cm apart along each edge) as
# independent, which they are not: on the 25 pool crops the principal point's error was 3.1×
# its σ at the 63rd percentile (a calibrated 2-D σ: 1×), so their σ are reported 3× wider
EVIDENCE_STD_SCALE = 3.0


def centre_in_box(C: np.ndarray, box) -> np.ndarray:
    """Whether camera centres C (3,) or (T, 3) cm lie in ``box`` ((x0, x1), (y0, y1), (z0, z1))
    — always True for ``box`` None."""
    if box is None:
        return np.ones(np.shape(C)[:-1], bool)
    b = np.asarray(box, float)
    return np.all((b[:, 0] <= C) & (C <= b[:, 1]), axis=-1)


@dataclass
class Scan:
    """The scan's best member ``t`` and what chose it: ``base`` and ``after``, the start's and
    ``t``'s share of aligned samples; ``best``, ``t``'s objective (alignment less the prior);
    ``objective(ts)`` → (alignment, objective, samples in view) per member; ``evidence``, the
    scorer (it projects through the scan's lens k1)."""

    evidence: OffFloor
    t: float
    best: float
    base: float
    after: float
    objective: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def scan(family, search, t: float, config, box=None, k1: float = 0.0,
         near_t: float | None = None) -> Scan | None:
    """The member maximising the painted backboards' and rims' alignment, coarse to fine from
    the start ``t`` (or ``near_t`` itself, when an earlier scan found it).

    Members whose camera centre leaves ``box`` are not candidates, and each candidate's
    alignment is docked ``config.prior_per_1000px`` per 1000 px its principal point lies from
    the start's, so that a chance alignment far away does not beat the lines near the prior.
    → None (keep the start) when no backboard or rim is in view of the start, or when no member
    beats it by ``config.min_evidence_gain`` and the start itself aligns below
    ``config.finish_aligned_above``.
    """
    evidence = OffFloor(search, family, k1, t)
    if len(evidence.X) == 0:  # no backboard or rim near the view: nothing to score
        return None
    span = family.hi - family.lo
    pp_t = family.principal_point(t)
    per_px = np.linalg.norm(family.principal_point(t + 1e-3 * span) - pp_t) / (1e-3 * span)
    half = min(config.search_px / max(per_px, 1e-12), 0.49 * span)

    def objective(ts: np.ndarray, every: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raw, counts = evidence.scores(ts, every)
        scores = raw - config.prior_per_1000px * np.abs(ts - t) * per_px / 1000.0
        if box is not None:
            scores[~centre_in_box(family.centres(ts), box)] = -1.0
        return raw, scores, counts

    (base,), (best,), (n_in_view,) = objective(np.array([t]))
    if n_in_view == 0:
        return None
    best_t, centre = t, t
    # coarse members 50 px of principal point apart moved the samples 1.6 px (median frame);
    # 100 px apart scored better on the crops than 71, 50 or 17 (docs/MODEL.md). The fine stage
    # spans ±1 coarse step; both score every other sample, and finish() ends it
    stages = ((half, 11, 2), (half / 5, 7, 1))
    if near_t is not None:  # finish() aligns it
        stages, centre = ((0.0, 1, 1),), near_t
    for width, count, every in stages:
        ts = np.linspace(centre - width, centre + width, count)
        ts = ts[(ts > family.lo) & (ts < family.hi)]
        if len(ts) == 0:
            continue
        _, scores, _ = objective(ts, every)
        if scores.max() > best:
            best_t, best = float(ts[scores.argmax()]), float(scores.max())
        centre = best_t
    if best < base + config.min_evidence_gain and base < config.finish_aligned_above:
        return None
    after = best + config.prior_per_1000px * abs(best_t - t) * per_px / 1000.0
    return Scan(evidence, best_t, best, float(base), float(after), objective)


def finish(family, found: Scan, camera: Camera, box=None, obs=None
           ) -> tuple[float, float | None, tuple[Camera, np.ndarray | None] | None, float]:
    """The scan's member (``camera``, the pinhole member at ``found.t``) finished → (t, σ_t or
    None, (camera, covariance) of the joint fit or None, the alignment reached).

    With the floor's line samples of ``obs`` (the :class:`~.calibrate.Observations`) and no
    lens, the whole camera is fitted to them and the backboards (:func:`.camerafit.fit_free`);
    its result counts when the floor-exact member nearest its principal point keeps its centre
    in ``box``. Otherwise ``t`` is aligned sub-pixel, kept when its objective stays within 0.02
    of the scan's best. σ are ``EVIDENCE_STD_SCALE`` times the solver's.
    """
    evidence, best_t, after = found.evidence, found.t, found.after
    if obs is not None and not evidence.k1:
        joint = fit_free(camera, obs.lines_cm, obs.lines_px, obs.lines_normal, evidence)
        # the camera released is the member nearest its principal point (calibrate._from_joint)
        if joint is not None and centre_in_box(
                family.centres(np.array([family.nearest(joint[0].K[:2, 2])]))[0], box):
            cov = None if joint[1] is None else EVIDENCE_STD_SCALE ** 2 * joint[1]
            return best_t, None, (joint[0], cov), after
    aligned, std = evidence.align(best_t)
    std = None if std is None else EVIDENCE_STD_SCALE * std
    if family.lo < aligned < family.hi:
        (raw,), (score,), _ = found.objective(np.array([aligned]))
        if score >= found.best - 0.02:
            best_t, after = aligned, float(raw)
        else:
            std = None
    else:
        std = None
    return best_t, std, None, after


__all__ = ["EVIDENCE_STD_SCALE", "Scan", "centre_in_box", "finish", "scan"]
