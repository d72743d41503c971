"""One chooser: every hypothesis, whatever made it, judged by the heatmaps' likelihood.

Generators propose court→image homographies: RANSAC voting over the decoded keypoints
(:mod:`.vote`, its choice refined against the painted lines), the global search of the
likelihood (:mod:`.search`) and, with several readings, RANSAC over all their keypoints.
Every plausible proposal (the checks of :func:`.fit.check_homography`, the floor-distance
one strict: only voting's line evidence admits an unusual floor scale) is scored by the
pooled likelihood of every network's heatmaps (:mod:`.likelihood`) and by its alignment with
the painted lines (:class:`.refine.LineSearch`, the same coarse radius for all).

The rule (``SearchConfig``, fixed on the tuning sets, docs/REGISTRATION.md): voting's choice
stands unless another hypothesis ``c`` has ``L(c) + line_weight · E(c)`` higher and a
likelihood ``L(c) ≥ switch_ratio · L(voting)`` (``L(c) > L(voting)`` when voting's own is
≤ 0; ``L(c) > 0`` when voting found nothing) and, when voting's choice was refined against
the lines, ``c`` lies beyond ``keep_within_cm`` of it: near the optimum the likelihood is flat
and the lines do the fine fit, so the switch is kept for frames the heatmaps say voting got
wrong. A switched-to hypothesis is
refined against the lines like voting's, and the refinement is kept only when the likelihood
does not reject it (a drop of more than ``refine_guard`` of its score). Where the lines did
not refine the chosen hypothesis (too few in view, or rejected), the likelihood does the fine
fit: a climb from it replaces it when it scores higher.

No hypothesis is *supported* unless its likelihood is above 0 — the score of the
all-background reading, "no court keypoint anywhere": a camera whose keypoints land where the
network sees background explains the heatmaps worse than no camera. With none supported the
fallback camera is returned.

The confidence carries the margin between the chosen hypothesis and the best *distant* one
(official metric beyond ``SearchConfig.distinct_cm``): two readings the heatmaps support
alike (a mirror-ambiguous view) make any choice a guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..court import KeypointGrid
from ..homography import apply_homography, normalized_homography
from ..metric import pairwise_errors_cm
from .climb import climb
from .fit import Fit, RegistrationConfig, check_homography
from .dictionary import normalised_from_image
from .likelihood import KEYPOINT_FLOOR, LikelihoodMaps
from .refine import LineSearch, Refinement, refine_homography
from .vote import COARSE_EVERY, COARSE_RADIUS_PX, Vote

SUPPORT_MIN = 0.0  # the all-background reading's log-likelihood ratio
POLISH_SIGMAS_HM = (0.0, 1.0)  # the heatmaps' fine fit climbs from these soft starts


@dataclass
class Candidate:
    """One hypothesis as the chooser sees it."""

    source: str
    H: np.ndarray  # court cm → image px, H[2, 2] = 1
    fit: Fit
    used: np.ndarray
    refinement: Refinement | None = None
    likelihood: float = float("nan")
    evidence: float = float("nan")  # coarse line alignment; NaN: not measured yet


@dataclass
class Choice:
    """What the chooser returns: the chosen candidate (None: nothing supported), the
    margin to the best distant one, and every candidate's summary."""

    chosen: Candidate | None
    margin: float
    switched: bool
    summary: dict


def _px(H) -> np.ndarray:
    return normalized_homography(np.asarray(H, float))


def _as_P(H: np.ndarray) -> np.ndarray:
    return np.concatenate([H[:, :2], np.zeros((3, 1)), H[:, 2:]], axis=1)


def candidate_from_homography(source: str, H, points_px, kp, grid: KeypointGrid, size,
                              config: RegistrationConfig) -> Candidate:
    """A proposal as a candidate: its inliers among the detected keypoints (within the
    RANSAC threshold) and the plausibility checks (the floor-distance one soft, as voting's)."""
    H = _px(H)
    detected = kp.detected.copy()
    detected[grid.n_grid:] = False
    idx = np.flatnonzero(detected)
    inliers = np.zeros(len(points_px), bool)
    rmse = float("nan")
    if len(idx):
        residual = np.linalg.norm(apply_homography(H, grid.grid_points_cm[idx])
                                  - points_px[idx], axis=1)
        threshold = config.ransac_threshold_px * size[0] / 960
        inliers[idx[residual < threshold]] = True
        if inliers.any():
            rmse = float(np.sqrt(np.mean(residual[residual < threshold] ** 2)))
    visible = points_px[inliers] if inliers.sum() >= 2 else np.zeros((0, 2))
    reason, camera, distance, ms = check_homography(H, size, config, visible, soft_distance=True)
    fit = Fit(reason, H, inliers, rmse, distance, camera, ms,
              config.min_distance_cm <= distance <= config.max_distance_cm)
    return Candidate(source, H, fit, detected)


def choose(ballot: Vote | None, proposals: list[tuple[str, np.ndarray]],
           experts: list[LikelihoodMaps], grid: KeypointGrid, image_bgr: np.ndarray,
           points_px: np.ndarray, kp, config: RegistrationConfig,
           search: LineSearch) -> Choice:
    """Score voting's choice and hypotheses and the ``proposals`` (named homographies)
    together; apply the rule of the module docstring."""
    size = (image_bgr.shape[1], image_bgr.shape[0])
    sc = config.search
    incumbent = None
    candidates: list[Candidate] = []
    if ballot is not None and ballot.chosen is not None:
        h = ballot.chosen
        final = h.refinement.H if h.refinement is not None and h.refinement.accepted else h.fit.H
        incumbent = Candidate(f"voting: {h.name}", _px(final), h.fit, h.used, h.refinement)
        candidates.append(incumbent)
    if ballot is not None:  # voting measured their coarse line alignment already
        for h in ballot.hypotheses:
            if h.plausible and h is not getattr(ballot, "chosen", None):
                candidates.append(Candidate(f"voting: {h.name}", _px(h.fit.H), h.fit, h.used,
                                            evidence=h.evidence))
    for name, H in proposals:  # an unusual floor scale is for voting's line evidence alone
        c = candidate_from_homography(name, H, points_px, kp, grid, size, config)
        if not c.fit.reason and c.fit.distance_ok:
            candidates.append(c)
    if not candidates:
        return Choice(None, 0.0, False, {"candidates": 0})
    Hs = np.stack([c.H for c in candidates])
    L = sum(e.score_homographies(Hs, grid, size) for e in experts)
    unmeasured = [i for i, c in enumerate(candidates) if not np.isfinite(c.evidence)]
    E = search.scores([Hs[i] for i in unmeasured], COARSE_RADIUS_PX, COARSE_EVERY)
    for i, (ev, _) in zip(unmeasured, E):
        candidates[i].evidence = float(ev)
    for c, like in zip(candidates, L):
        c.likelihood = float(like)
    objective = np.array([c.likelihood + sc.line_weight * c.evidence for c in candidates])
    best = candidates[int(np.argmax(objective))]
    chosen, switched = incumbent, False
    if incumbent is None or best is not incumbent:
        base = incumbent.likelihood if incumbent is not None else SUPPORT_MIN
        beats = (best.likelihood > base if base <= SUPPORT_MIN
                 else best.likelihood >= sc.switch_ratio * base)
        fitted = incumbent is not None and incumbent.refinement is not None \
            and incumbent.refinement.accepted
        if fitted and beats and sc.keep_within_cm > 0:
            beats = _distance_cm(best.H, incumbent.H, size) >= sc.keep_within_cm
        if incumbent is None or beats:
            chosen, switched = best, True
    if chosen is not None and chosen.likelihood <= SUPPORT_MIN and incumbent is None:
        chosen = None
    if chosen is not None and switched and config.refine_lines:
        _refine(chosen, experts, grid, image_bgr, points_px, config, search, size)
    polished = False
    if chosen is not None and not (chosen.refinement is not None and chosen.refinement.accepted):
        polished = _polish(chosen, experts, grid, points_px, kp, config, size)
        if polished:
            chosen = polished
            switched = True
    margin = _margin(chosen, candidates, size, sc.distinct_cm) if chosen is not None else 0.0
    summary = {"candidates": len(candidates), "switched": switched,
               "chosen": None if chosen is None else chosen.source,
               "likelihood": None if chosen is None else round(chosen.likelihood, 1),
               "voting_likelihood": None if incumbent is None else round(incumbent.likelihood, 1),
               "margin": round(float(margin), 1)}
    return Choice(chosen, float(margin), switched, summary)


def _refine(c: Candidate, experts, grid, image_bgr, points_px, config, search, size) -> None:
    """Refine ``c`` against the lines; keep the result unless the likelihood rejects it."""
    inl = np.flatnonzero(c.fit.inliers[: grid.n_grid])
    r = refine_homography(image_bgr, c.H, grid.court, grid.grid_points_cm[inl], points_px[inl],
                          config.refine, search)
    if r.accepted:
        after = float(sum(e.score_homographies(r.H, grid, size)[0] for e in experts))
        if after < c.likelihood - config.search.refine_guard * abs(c.likelihood):
            r.accepted = False
            r.reason = (f"refinement: likelihood {after:.0f} against {c.likelihood:.0f} before; "
                        "the heatmaps reject it")
    c.refinement = r
    if r.accepted:
        c.H = _px(r.H)


def _polish(c: Candidate, experts, grid, points_px, kp, config, size):
    """Where the lines did not refine ``c``, its fine fit from the heatmaps: a climb of the
    likelihood from it (:func:`.climb.climb`) → a new candidate when it scores higher and
    stays plausible, else None."""
    norm = normalised_from_image(size)
    n = config.search.max_evaluations
    best, after = None, -np.inf
    for sigma in POLISH_SIGMAS_HM:  # straight up, and from a one-cell blur's optimum
        start = norm @ c.H if sigma == 0 else climb(norm @ c.H, [e.soft(sigma) for e in experts],
                                                    grid, n)
        H = np.linalg.solve(norm, climb(start, experts, grid, n, KEYPOINT_FLOOR))
        score = float(sum(e.score_homographies(H, grid, size)[0] for e in experts))
        if score > after:
            best, after = H, score
    H = best
    if not after > c.likelihood:
        return None
    out = candidate_from_homography(f"{c.source}, climbed", H, points_px, kp, grid, size, config)
    if out.fit.reason or not out.fit.distance_ok:
        return None
    out.likelihood, out.evidence, out.refinement = after, c.evidence, c.refinement
    return out


def _distance_cm(H_a, H_b, size) -> float:
    """The official metric between two floor homographies (court cm → image px)."""
    return float(pairwise_errors_cm(np.stack([_as_P(H_a), _as_P(H_b)]), *size)[0, 1])


def _margin(chosen: Candidate, candidates: list[Candidate], size, distinct_cm: float) -> float:
    """The chosen likelihood minus the best likelihood of a candidate beyond
    ``distinct_cm`` from it (the chosen's own when none is that far)."""
    others = [c for c in candidates if c is not chosen]
    if not others:
        return float("inf")
    P = np.stack([_as_P(chosen.H)] + [_as_P(c.H) for c in others])
    far = pairwise_errors_cm(P, *size)[0, 1:] > distinct_cm
    distant = [c.likelihood for c, f in zip(others, far) if f]
    return chosen.likelihood - max(distant) if distant else float("inf")
