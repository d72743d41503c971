"""Softmax heatmaps → :class:`Registration`: keypoints, fit, confidence or fallback (§3.1, §4.2).

:func:`register_heatmaps` is the whole post-processing of one image: it decodes the
keypoints (:mod:`.keypoints`), maps them to pixels of the original image, fits the
homography and camera (:mod:`.fit`) and, when no fit is plausible, returns the fallback
camera (:mod:`.fallback`) with status ``"fallback"`` and the reason, so that
``Registration.camera`` is never None. :func:`refine_registration` then takes an ok fit's
refinement against the painted lines of the image (:mod:`.refine`), and :func:`calibrate_registration`
estimates the full camera — focal length, principal point — from it (:mod:`.calibrate`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..camera import Camera, resize_points
from ..challenge import CHALLENGE_SIZE
from ..court import PAPER_GRID, KeypointGrid
from ..errors import DegenerateGeometryError, InputError, KalicalibError, as_array
from ..heatmaps import HEATMAP_STRIDE, heatmap_to_image_px
from ..homography import estimate_homography, normalized_homography
from .backboards import centre_in_box
from .calibrate import Observations, estimate_camera, resolve_mode, with_k1
from .choose import choose
from .fallback import camera_at_size, mean_camera
from .fit import Fit, RegistrationConfig, check_homography, fit_keypoints
from .keypoints import decode_keypoints
from .lens import LensEstimate, estimate_k1
from .likelihood import LikelihoodMaps
from .refine import LineSearch, Refinement, refine_homography
from .result import Registration
from .search import search_homographies
from .vote import vote


def register_heatmaps(probs, grid: KeypointGrid = PAPER_GRID, image_size=CHALLENGE_SIZE,
                      config: RegistrationConfig = RegistrationConfig(),
                      fallback_camera: Camera | None = None,
                      stride: int = HEATMAP_STRIDE, image_bgr: np.ndarray | None = None,
                      experts: list[LikelihoodMaps] | None = None) -> Registration:
    """Register one image from its softmax heatmaps.

    Args:
        probs: (C, h, w) softmax probabilities, C = ``grid.n_channels`` (background last),
            at 1/``stride`` of the network input (input size = (w·stride, h·stride)).
        grid: the keypoint grid the channels follow.
        image_size: (W, H) of the original image; keypoints are rescaled to it.
        fallback_camera: returned when registration fails; default the mean camera.
        image_bgr: the original image; with it ``config.voting`` chooses among hypotheses by
            the painted lines (:mod:`.vote`) and ``config.refine_lines`` refines the fit.
        experts: more readings of the same image (other networks, the mirrored image) as
            :class:`.likelihood.LikelihoodMaps`: with ``config.search`` every hypothesis is
            scored by the sum of their likelihoods and these heatmaps' own (:mod:`.choose`).
    """
    t0 = time.perf_counter()
    p = as_array(probs, (None, None, None), "heatmaps", dtype=np.float32)
    if p.shape[0] != grid.n_channels:
        raise InputError(f"heatmaps: {p.shape[0]} channels, the grid needs {grid.n_channels}")
    if image_bgr is not None:
        image_size = (image_bgr.shape[1], image_bgr.shape[0])
    w, h = (int(round(s)) for s in as_array(image_size, (2,), "image_size"))
    if w <= 0 or h <= 0:
        raise InputError(f"image_size: must be positive, got {w}x{h}")
    input_size = (p.shape[2] * stride, p.shape[1] * stride)
    kp = decode_keypoints(p, grid.n_keypoints, config.decoder, config.min_score)
    points_px = resize_points(heatmap_to_image_px(kp.points_hm, stride), input_size, (w, h))
    t1 = time.perf_counter()
    agreement, evidence, refinement, search, choice = None, None, None, None, None
    if config.voting and image_bgr is not None:
        ballot = vote(image_bgr, points_px, kp, grid, config)
        search = ballot.search
        if ballot.chosen is None:
            used, fit = np.zeros(len(kp.scores), bool), Fit(ballot.reason())
        else:
            used, fit = ballot.chosen.used, ballot.chosen.fit
            agreement, evidence = ballot.agreement, ballot.chosen.evidence
            refinement = ballot.chosen.refinement
        if config.search.enabled:
            t_search = time.perf_counter()
            readings = [LikelihoodMaps.from_probs(p, grid.n_keypoints, stride=stride),
                        *(experts or [])]
            known = [hyp.fit.H for hyp in ballot.hypotheses if hyp.plausible]
            found = search_homographies(readings, grid, (w, h), config.search, known)
            t_choose = time.perf_counter()
            proposals = [("search", H) for H in found] + _pooled_keypoint_fits(
                readings, (kp, points_px), grid, (w, h), config)
            choice = choose(ballot, proposals, readings, grid, image_bgr, points_px, kp, config,
                            search)
            chosen = choice.chosen
            if chosen is None:
                used, fit = np.zeros(len(kp.scores), bool), Fit(
                    f"no hypothesis is supported by the heatmaps ({ballot.reason()})"
                    if ballot.chosen is None else "no hypothesis is supported by the heatmaps")
            elif choice.switched:
                used, fit, refinement = chosen.used, chosen.fit, chosen.refinement
                evidence, agreement = chosen.evidence, 0.5
            choice.summary["search_ms"] = 1e3 * (t_choose - t_search)
            choice.summary["choose_ms"] = 1e3 * (time.perf_counter() - t_choose)
    else:
        used, fit = fit_keypoints(points_px, kp, grid, (w, h), config)
    t2 = time.perf_counter()
    timings = {"keypoints": 1e3 * (t1 - t0), "homography": 1e3 * (t2 - t1) - fit.camera_ms,
               "camera": fit.camera_ms}
    common = dict(image_size=(w, h), keypoints_px=points_px, scores=kp.scores, used=used,
                  reprojection_error_px=fit.rmse, distance_cm=fit.distance, timings_ms=timings,
                  court=grid.court)
    if fit.reason:
        return _fallback(fit, common, fallback_camera)
    threshold = config.ransac_threshold_px * w / CHALLENGE_SIZE[0]
    n_in, n_used = int(fit.inliers.sum()), int(used.sum())
    # (a hypothesis the search found may use no detected keypoint: no keypoint support)
    support = n_in / n_used * min(1.0, n_in / 8) if n_used else 0.0

    if choice is not None:  # two readings supported alike make any choice a guess
        m = max(choice.margin, 0.0)
        unambiguous = 1.0 if not np.isfinite(m) else m / (m + config.search.margin_scale)
    else:
        unambiguous = 1.0

    def from_evidence(alignment: float) -> float:  # lines, support, agreement, margin
        return float(np.clip(alignment * support * (0.5 + 0.5 * agreement) * unambiguous, 0, 1))

    if evidence is None:  # the heuristic of the keypoints alone
        confidence = (float(kp.scores[fit.inliers].mean()) * support
                      * max(0.0, 1.0 - fit.rmse / threshold))
    else:
        confidence = from_evidence(evidence)
    reg = Registration(
        status="ok", reason="", camera=fit.camera, homography_court_to_image=fit.H,
        homography_image_to_court=normalized_homography(np.linalg.inv(fit.H)),
        inliers=fit.inliers, confidence=float(np.clip(confidence, 0, 1)),
        choice=None if choice is None else choice.summary, **common)
    if config.refine_lines and image_bgr is not None:
        made_ms = 0.0
        if refinement is None:  # voting refines its finalists; a single fit is refined here
            t3 = time.perf_counter()
            search = search or LineSearch(image_bgr, grid.court, config.refine)
            inl = np.flatnonzero(reg.inliers[: grid.n_grid])
            refinement = refine_homography(image_bgr, reg.homography_court_to_image, grid.court,
                                           grid.grid_points_cm[inl], reg.keypoints_px[inl],
                                           config.refine, search)
            made_ms = 1e3 * (time.perf_counter() - t3)
        reg = refine_registration(reg, grid, config, refinement)
        reg.timings_ms["refine"] += made_ms
        if evidence is not None and reg.refinement["accepted"]:
            reg.confidence = from_evidence(reg.refinement["score_after"])
    if image_bgr is not None and search is None and _needs_search(config, (w, h)):
        search = LineSearch(image_bgr, grid.court, config.refine)
    matches = refinement.matches if refinement is not None and refinement.accepted else None
    return calibrate_registration(reg, grid, config, search, matches)


def _pooled_keypoint_fits(readings: list[LikelihoodMaps], own, grid: KeypointGrid, size,
                          config: RegistrationConfig) -> list[tuple[str, np.ndarray]]:
    """With several readings (experts, a mirrored image), one more hypothesis: RANSAC over
    every reading's decoded keypoints together — where two networks each got a different
    half of the channels right, only their union holds the whole court. ``own``: the first
    reading's keypoints and their pixels, already decoded."""
    if len(readings) < 2:
        return []
    court, image = [], []
    for i, r in enumerate(readings):
        if i == 0:
            kp, px = own
        else:
            kp = decode_keypoints(r.probs, grid.n_keypoints, config.decoder, config.min_score)
            px = resize_points(heatmap_to_image_px(kp.points_hm, r.stride), r.input_size, size)
        on = np.flatnonzero(kp.detected[: grid.n_grid])
        court.append(grid.grid_points_cm[on])
        image.append(px[on])
    court_cm, image_px = np.concatenate(court), np.concatenate(image)
    if len(court_cm) < config.min_points:
        return []
    threshold = config.ransac_threshold_px * size[0] / CHALLENGE_SIZE[0]
    try:
        H, _ = estimate_homography(court_cm, image_px, threshold)
    except KalicalibError:
        return []
    return [("every reading's keypoints", H)]


def _fallback(fit: Fit, common: dict, fallback_camera: Camera | None) -> Registration:
    image_size = common["image_size"]
    camera = camera_at_size(fallback_camera, image_size) if fallback_camera is not None \
        else mean_camera(image_size)
    H = normalized_homography(camera.floor_homography)
    inliers = fit.inliers if fit.inliers is not None else np.zeros(len(common["scores"]), bool)
    return Registration(
        status="fallback", reason=fit.reason, camera=camera, homography_court_to_image=H,
        homography_image_to_court=normalized_homography(np.linalg.inv(H)), inliers=inliers,
        confidence=0.0, **common)


def refine_registration(reg: Registration, grid: KeypointGrid, config: RegistrationConfig,
                        result: Refinement) -> Registration:
    """``reg`` with its homography replaced by ``result``, a refinement of it against the
    painted lines of its image (:func:`.refine.refine_homography`).

    Only an ok registration is refined; the refined fit must pass the same plausibility
    checks, else the input fit is kept. ``reg.refinement`` records what happened.
    """
    if not reg.ok:
        return reg
    t0 = time.perf_counter()
    inliers = np.flatnonzero(reg.inliers[: grid.n_grid])
    changes = {}
    if result.accepted:
        reason, camera, distance, _ = check_homography(result.H, reg.image_size, config,
                                                       reg.keypoints_px[inliers],
                                                       soft_distance=config.voting)
        if reason:
            result.accepted, result.reason = False, f"refinement: refined fit rejected ({reason})"
        else:
            changes = dict(camera=camera, homography_court_to_image=result.H, distance_cm=distance,
                           homography_image_to_court=normalized_homography(np.linalg.inv(result.H)))
    timings = {**reg.timings_ms, "refine": 1e3 * (time.perf_counter() - t0)}
    return dataclasses.replace(reg, refinement=result.as_dict(), timings_ms=timings, **changes)


def calibrate_registration(reg: Registration, grid: KeypointGrid, config: RegistrationConfig,
                           search: LineSearch | None = None, matches: tuple | None = None
                           ) -> Registration:
    """``reg`` with the full camera: focal length and principal point by ``config.camera``
    (:func:`.calibrate.estimate_camera`), radial distortion k1 from the straight lines by
    ``config.lens`` (:func:`.lens.estimate_k1`, which needs ``search``), and their provenance.

    k1 is tested with the camera the pinhole stage released (its intrinsics normalise the
    lines); with k1, the floor homography fitted together with it (undistorted pixels)
    replaces the input one and the camera is estimated again, through the lens (the backboards
    score only the member nearest the pinhole camera's principal point, then align it). The
    floor-exact camera is kept when an estimate fails the plausibility checks. ``matches``:
    the line refinement's (court cm, px, normals).
    """
    if not reg.ok:
        return reg
    t0 = time.perf_counter()
    inl = np.flatnonzero(reg.inliers[: grid.n_grid])
    rims = np.asarray(grid.rim_indices, int)
    obs = Observations(grid.grid_points_cm[inl], reg.keypoints_px[inl],
                       grid.points_cm[rims], reg.keypoints_px[rims], reg.scores[rims])
    if matches is not None:
        obs.lines_cm, obs.lines_px, obs.lines_normal = matches
    H = reg.homography_court_to_image
    try:
        camera, provenance = estimate_camera(H, reg.image_size, obs, config.camera, search,
                                             camera_box_cm=config.camera_box_cm)
        _check_box(camera, config.camera_box_cm)
        lens = LensEstimate(0.0, None, 0, "assumed: 0 (lens estimation off)")
        if config.lens.enabled and search is not None:
            lens = estimate_k1(search, H, camera.K, config.lens)
        if lens.k1:  # the camera again, through the lens
            H, obs = lens.H, _undistorted(obs, with_k1(camera, lens.k1))
            found = provenance["principal_point_px"]["source"].startswith("estimated")
            camera, provenance = estimate_camera(H, reg.image_size, obs, config.camera, search,
                                                 lens.k1, config.camera_box_cm,
                                                 camera.K[:2, 2] if found else None)
            _check_box(camera, config.camera_box_cm)
        provenance["k1"] = lens.as_dict()
        H = normalized_homography(camera.floor_homography)
        changes = dict(camera=camera, homography_court_to_image=H,
                       homography_image_to_court=normalized_homography(np.linalg.inv(H)))
    except KalicalibError as exc:
        changes, provenance = {}, {"error": f"camera estimate rejected ({exc}); the floor-exact "
                                            f"camera nearest the image centre is kept"}
    timings = {**reg.timings_ms, "calibrate": 1e3 * (time.perf_counter() - t0)}
    return dataclasses.replace(reg, camera_provenance=provenance, timings_ms=timings, **changes)


def _needs_search(config: RegistrationConfig, image_size) -> bool:
    """Whether the camera stage reads the image (the lens, or the backboards in free mode)."""
    free = isinstance(resolve_mode(config.camera.principal_point, image_size), str)
    return config.lens.enabled or (free and config.camera.backboards)


def _check_box(camera: Camera, box) -> None:
    if not centre_in_box(camera.C, box):
        raise DegenerateGeometryError("its centre is outside camera_box_cm")


def _undistorted(obs: Observations, lens_camera: Camera) -> Observations:
    """The observations in the pixels of the undistorted image (the line samples, found
    in the distorted image, are dropped: k1's fit already used them)."""
    return dataclasses.replace(obs, floor_px=lens_camera.undistort_px(obs.floor_px),
                               lines_cm=np.zeros((0, 2)), lines_px=np.zeros((0, 2)),
                               lines_normal=np.zeros((0, 2)))
