"""Hypothesis voting: many fits of the keypoints, judged by the painted lines of the image.

One RANSAC pass over every detected keypoint fails in two ways: a few confidently wrong
keypoints (a mirrored key, a row off by one) pull the fit to an implausible camera, and the
plausibility checks cannot tell a right unusual view from a wrong usual one. Here each of
several point sets (all keypoints, without the border-cut ones, only the strong ones, each
half of the court) is fitted at each of several RANSAC thresholds; every fit is checked for
plausibility inside the loop (camera box, focal length and height through
:func:`~kalicalib.homography.homography_to_camera`); the floor-distance scale check is one
signal among others — a fit failing only it needs strong image evidence. The plausible fits
are ranked by their alignment with the painted lines (:class:`~.refine.LineSearch`) within
a few pixels — an unrefined fit is that far off — not by inlier count alone; with line
refinement on, the best distinct few are refined and the best refined alignment wins.

A fit that one RANSAC pass would not have made (a subset, a tighter threshold, an unusual
floor scale) must align better than the same fit moved off the lines, and — with refinement
on — be confirmed by an accepted refinement: on the harsh set, subsets that passed the
plausibility checks alone produced kilometre-off cameras where the single pass fell back.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..court import KeypointGrid
from ..metric import pairwise_errors_cm
from .fit import Fit, RegistrationConfig, fit_set
from .keypoints import Keypoints
from .refine import LineSearch, Refinement, refine_homography

STRONG_SCORE = 0.3  # keypoints at least this sure form the "strong" point set
AGREE_CM = 50.0  # two fits agree when their official-metric distance is below this
COARSE_RADIUS_PX = 6.0  # the alignment of unrefined fits is judged this loosely (at 960)
COARSE_EVERY = 3  # the coarse ranking looks at every third line sample
NULL_SHIFT_PX = 20.0  # how far off the lines a fit is moved to measure chance alignment
MIN_EXCESS = 0.0  # the alignment a non-primary fit needs above chance
PRIMARY_SETS = ("all", "no-border")
REFINE_TOP = 2  # distinct hypotheses refined before choosing
CLEAR_LEAD = 0.15  # a coarse-evidence lead this large skips refining the runner-up
SETTLED_SCORE = 0.85  # so does a refined leader this well aligned
VOTING_RANSAC_ITERS = 200  # per hypothesis: ten small fits instead of one large


@dataclass
class Hypothesis:
    """One fit of one point set at one RANSAC threshold, and its image evidence."""

    name: str
    used: np.ndarray
    fit: Fit
    primary: bool = False  # what one RANSAC pass would fit: no line evidence required
    evidence: float = float("nan")  # alignment score with the painted lines
    chance: float = 0.0  # the alignment of the same fit moved off the lines
    refinement: Refinement | None = None

    @property
    def excess(self) -> float:
        return self.evidence - self.chance

    @property
    def final_evidence(self) -> float:
        """The alignment after refinement when it was refined, else the coarse one."""
        if self.refinement is None:
            return self.evidence
        return max(self.refinement.score_after if self.refinement.accepted else 0.0,
                   self.refinement.score_before)

    @property
    def plausible(self) -> bool:
        return not self.fit.reason


@dataclass
class Vote:
    """The outcome of voting: the chosen hypothesis (None when none is plausible), every
    hypothesis tried, and the share of plausible ones that agree with the chosen."""

    chosen: Hypothesis | None
    hypotheses: list[Hypothesis]
    agreement: float = 0.0
    search: LineSearch | None = None  # the image's ridge search, for the later stages

    def reason(self) -> str:
        """Why no hypothesis was chosen: how many were tried and what failed them."""
        counts = Counter(_kind(h) for h in self.hypotheses)
        tried = ", ".join(f"{n} {kind}" for kind, n in counts.most_common())
        return f"no plausible hypothesis among {len(self.hypotheses)} fits ({tried})"


def _kind(h: Hypothesis) -> str:
    if h.plausible and not h.fit.distance_ok:
        return "with too little line evidence for their floor scale"
    return h.fit.reason.split(":")[0] if h.fit.reason else "plausible"


def point_sets(kp: Keypoints, grid: KeypointGrid, config: RegistrationConfig
               ) -> list[tuple[str, np.ndarray]]:
    """Named (K,) masks of grid keypoints to fit, distinct, each with enough points."""
    detected = kp.detected.copy()
    detected[grid.n_grid:] = False
    x = np.zeros(len(detected))
    x[: grid.n_grid] = grid.grid_points_cm[:, 0]
    half = grid.court.length_cm / 2
    candidates = [("all", detected), ("no-border", detected & ~kp.touches_border),
                  ("strong", detected & (kp.scores >= STRONG_SCORE)),
                  ("left half", detected & (x <= half + 1.0)),
                  ("right half", detected & (x >= half - 1.0))]
    out, seen = [], set()
    for name, mask in candidates:
        key = mask.tobytes()
        if mask.sum() >= config.min_points + 1 and key not in seen:
            seen.add(key)
            out.append((name, mask))
    return out or [("all", detected)]


def vote(image_bgr: np.ndarray, points_px: np.ndarray, kp: Keypoints, grid: KeypointGrid,
         config: RegistrationConfig) -> Vote:
    """Fit every point set at every threshold and choose by image evidence.

    Args:
        image_bgr: (H, W, 3) the original image (for the line evidence).
        points_px: (K, 2) keypoints in its pixels (NaN if not detected).
    """
    size = (image_bgr.shape[1], image_bgr.shape[0])
    search = LineSearch(image_bgr, grid.court, config.refine)
    hypotheses, seen, fits = [], set(), {}
    for name, mask in point_sets(kp, grid, config):
        # loosest threshold first; each tighter one refits the previous inliers (quick)
        for k, threshold in enumerate(sorted(config.voting_thresholds_px, reverse=True)):
            # RANSAC is seeded: the same points at the same threshold give the same fit
            fit = fits.get((mask.tobytes(), threshold))
            if fit is None:
                cfg = dataclasses.replace(config, ransac_threshold_px=threshold)
                fit = fits[mask.tobytes(), threshold] = fit_set(
                    points_px, mask, grid, size, cfg, soft_distance=True,
                    max_iters=VOTING_RANSAC_ITERS)
            key = None if fit.inliers is None else fit.inliers.tobytes()
            if key not in seen or key is None:  # the same inliers give the same fit
                primary = k == 0 and name in PRIMARY_SETS
                hypotheses.append(Hypothesis(f"{name} @ {threshold:g} px", mask, fit, primary))
                seen.add(key)
            if fit.inliers is not None and fit.inliers.sum() > config.min_points:
                mask = fit.inliers
    shift = np.array([[1, 0, NULL_SHIFT_PX * search.scale],
                      [0, 1, NULL_SHIFT_PX * search.scale], [0, 0, 1]])
    plausible = [h for h in hypotheses if h.plausible]
    against_chance = [h for h in plausible if not (h.primary and h.fit.distance_ok)]
    scores = search.scores([h.fit.H for h in plausible]
                           + [shift @ h.fit.H for h in against_chance],
                           COARSE_RADIUS_PX, COARSE_EVERY)
    for h, (score, _) in zip(plausible, scores):
        h.evidence = score
    for h, (score, _) in zip(against_chance, scores[len(plausible):]):
        h.chance = score
    # a fit one RANSAC pass would make stands as it is; any other must beat chance, and an
    # unusual floor scale by ``min_evidence``
    eligible = [h for h in hypotheses if h.plausible and (
        (h.fit.distance_ok and (h.primary or h.excess > MIN_EXCESS))
        or h.excess >= config.min_evidence)]
    if not eligible:
        return Vote(None, hypotheses, search=search)
    ranked = sorted(eligible, key=lambda h: (-round(h.evidence, 3), -int(h.fit.inliers.sum())))
    agrees = _agreements(ranked, size)
    chosen = ranked[0]
    if config.refine_lines:
        finalists = [ranked[i] for i in _distinct(agrees)][:REFINE_TOP]
        if len(finalists) > 1 and finalists[0].evidence - finalists[1].evidence >= CLEAR_LEAD:
            finalists = finalists[:1]
        for i, h in enumerate(finalists):
            if i and finalists[0].refinement.accepted and \
                    finalists[0].refinement.score_after >= SETTLED_SCORE:
                finalists = finalists[:1]  # the leader's lines are found: settled
                break
            inl = np.flatnonzero(h.fit.inliers[: grid.n_grid])
            h.refinement = refine_homography(image_bgr, h.fit.H, grid.court,
                                             grid.grid_points_cm[inl], points_px[inl],
                                             config.refine, search)
        # a fit one RANSAC pass would not make needs the lines to confirm it
        confirmed = [h for h in finalists if (h.primary and h.fit.distance_ok)
                     or h.refinement.accepted]
        if not confirmed:
            return Vote(None, hypotheses, search=search)
        chosen = max(confirmed, key=lambda h: h.final_evidence)
    k = next(i for i, h in enumerate(ranked) if h is chosen)
    others = np.delete(agrees[k], k)  # the share of the other eligible fits agreeing
    return Vote(chosen, hypotheses, float(others.mean()) if len(others) else 1.0, search)


def _agreements(ranked: list[Hypothesis], size) -> np.ndarray:
    """(N, N) whether two fits agree: their official-metric distance below ``AGREE_CM``."""
    return pairwise_errors_cm(np.stack([h.fit.camera.P for h in ranked]), *size) < AGREE_CM


def _distinct(agrees: np.ndarray) -> list[int]:
    """Indices of the ranked fits that agree with no better-ranked kept one."""
    kept: list[int] = []
    for i in range(len(agrees)):
        if not agrees[i, kept].any():
            kept.append(i)
    return kept
