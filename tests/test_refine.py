"""Line refinement and hypothesis voting against the pixels of rendered frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

import kalicalib.registration.refine as refine
from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.errors import InputError
from kalicalib.homography import homography_to_camera, normalized_homography
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import RegistrationConfig, register_heatmaps
from kalicalib.registration.fit import plausibility_distance_cm
from kalicalib.registration.refine import LineSearch, refine_homography
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.synthetic.blank import render_blank_court

SIZE = (960, 540)
# the engine with everything but lens distortion (a homography cannot model a lens)
RENDERER = SyntheticRenderer(seed=3, appearance=AppearanceConfig(lens_distortion=False))


def _error_cm(H, truth: Camera) -> float:
    camera = homography_to_camera(H, truth.image_size)
    return float(per_image_errors_cm(camera.P[None], truth.P[None], *truth.image_size)[0])


def _perturbed(truth: Camera, px: float, seed: int = 0) -> np.ndarray:
    """The true homography with the image corners moved by up to ``px`` each way."""
    w, h = truth.image_size
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float32)
    H = normalized_homography(truth.floor_homography)
    court = cv2.perspectiveTransform(corners[None], np.linalg.inv(H))[0]
    moved = corners + np.random.default_rng(seed).choice([-px, px], (4, 2)).astype(np.float32)
    return cv2.getPerspectiveTransform(court.astype(np.float32), moved).astype(float)


@pytest.fixture(scope="module")
def frame():
    result = RENDERER.frame(0)
    return result.image, result.camera


def test_an_8_px_corner_error_is_refined_back_under_3_cm(frame):
    image, truth = frame
    H = _perturbed(truth, 8.0)
    assert _error_cm(H, truth) > 5.0
    result = refine_homography(image, H)
    assert result.accepted and result.score_after > result.score_before
    assert _error_cm(result.H, truth) < 3.0


def _with_players(image, points, share: float, seed: int = 1):
    """``image`` with player-sized blobs (one kit colour each, 14 × 44 px) standing on line
    samples until ``share`` of ``points`` are covered; returns (image, share covered)."""
    rng = np.random.default_rng(seed)
    out, mask = image.copy(), np.zeros(image.shape[:2], np.uint8)
    inside = np.zeros(len(points), bool)
    while inside.mean() < share:
        u, v = points[rng.choice(np.flatnonzero(~inside))].astype(int)
        kit = tuple(int(c) for c in rng.integers(0, 255, 3))
        cv2.ellipse(out, (u, v - 16), (7, 22), 0, 0, 360, kit, -1, cv2.LINE_AA)
        cv2.ellipse(mask, (u, v - 16), (7, 22), 0, 0, 360, 255, -1)
        inside = mask[points[:, 1].astype(int), points[:, 0].astype(int)] > 0
    return out, float(inside.mean())


def test_refinement_holds_with_30_percent_of_the_lines_under_players(frame):
    image, truth = frame
    H_true = normalized_homography(truth.floor_homography)
    _, points, _, _ = LineSearch(image).visible(H_true, 20)
    covered, share = _with_players(image, points, 0.3)
    assert share >= 0.3
    result = refine_homography(covered, _perturbed(truth, 8.0))
    assert result.accepted
    assert _error_cm(result.H, truth) < 5.0


def test_a_refinement_that_lowers_the_alignment_is_rejected(frame, monkeypatch):
    image, truth = frame
    H = _perturbed(truth, 3.0)
    shift = np.array([[1, 0, 25.0], [0, 1, -15.0], [0, 0, 1]])
    monkeypatch.setattr(refine, "_round", lambda search, Hin, *a: (shift @ Hin, {
        "found": 100, "rms_px": 0.5, "reason": ""}))
    result = refine_homography(image, H)
    assert not result.accepted and result.score_after < result.score_before
    np.testing.assert_allclose(result.H, normalized_homography(H))
    assert "input fit is kept" in result.reason


def test_refinement_abstains_without_visible_markings(frame):
    _, truth = frame
    blank = render_blank_court(truth, truth.image_size)  # the floor, no lines drawn
    result = refine_homography(blank, _perturbed(truth, 8.0))
    assert not result.accepted and "found a painted line" in result.reason


def test_a_round_that_loses_every_line_sample_abstains(frame, monkeypatch):
    """A first round can move the fit until no sample is in view: the next round says so
    instead of failing on empty arrays."""
    image, truth = frame
    search = LineSearch(image)
    assert [len(a) for a in search.ridges(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                                          4.0)] == [0, 0]
    visible, calls = LineSearch.visible, []

    def none_after_the_first_round(self, H, margin_px):
        calls.append(margin_px)
        out = visible(self, H, margin_px)
        return out if len(calls) <= 1 else tuple(a[:0] for a in out)  # (scores do not ask)

    monkeypatch.setattr(LineSearch, "visible", none_after_the_first_round)
    result = refine_homography(image, _perturbed(truth, 8.0), search=search)
    assert not result.accepted and "only 0 of 0 line samples" in result.reason


def _horizon_view() -> Camera:
    """A real-looking main camera tilted up to the far stands: the floor distance of
    (W/4, H/2)–(3W/4, H/2) is far above the 1800 cm the plain check allows."""
    return Camera.look_at([1400, 3600, -700], [1400, -1500, -150], focal_px=900,
                          image_size=SIZE, roll_deg=0.5)


def test_a_true_camera_beyond_the_floor_scale_check_is_accepted_on_evidence():
    truth = _horizon_view()
    assert plausibility_distance_cm(np.linalg.inv(truth.floor_homography), SIZE) > 1800
    image = RENDERER.render_camera(truth, 0, 0).image
    probs = frame_targets(truth, PAPER_GRID, SIZE)["target"]  # the oracle's heatmaps
    plain = register_heatmaps(probs, PAPER_GRID, SIZE, RegistrationConfig(voting=False))
    assert plain.status == "fallback" and "implausible homography" in plain.reason
    voted = register_heatmaps(probs, PAPER_GRID, config=RegistrationConfig(voting=True),
                              image_bgr=image)
    assert voted.ok, voted.reason
    # near the horizon the metric's far grid points amplify any error: the mean camera
    # scores thousands of cm here, the plain check's fallback
    assert per_image_errors_cm(voted.camera.P[None], truth.P[None], *SIZE)[0] < 30.0


def test_evidence_never_admits_a_fit_beyond_the_evidence_distance_ceiling():
    """The same true horizon view (3477 cm) as above, with the ceiling set below it: no fit
    of it is plausible however well its lines align (a wrong fit 189 m off once was)."""
    truth = _horizon_view()
    image = RENDERER.render_camera(truth, 0, 0).image
    probs = frame_targets(truth, PAPER_GRID, SIZE)["target"]
    capped = register_heatmaps(probs, PAPER_GRID, config=RegistrationConfig(
        voting=True, max_evidence_distance_cm=3000.0), image_bgr=image)
    assert capped.status == "fallback" and "implausible homography" in capped.reason
    # a plain floor-distance check beyond the ceiling raises the ceiling with it
    raised = register_heatmaps(probs, PAPER_GRID, config=RegistrationConfig(
        voting=True, max_evidence_distance_cm=3000.0, max_distance_cm=4000.0), image_bgr=image)
    assert raised.ok, raised.reason


def test_the_oracle_with_voting_and_refinement_stays_under_2_cm():
    errors = []
    for i in range(6):
        result = RENDERER.frame(i)
        probs = frame_targets(result.camera, PAPER_GRID, SIZE)["target"]
        reg = register_heatmaps(probs, PAPER_GRID, config=RegistrationConfig(
            voting=True, refine_lines=True), image_bgr=result.image)
        assert reg.ok and reg.refinement is not None
        errors.append(per_image_errors_cm(reg.camera.P[None], result.camera.P[None], *SIZE)[0])
    assert np.mean(errors) < 2.0


def _reference_ridges(image, points, normals, half_width, radius, scale):
    """The ridge search written plainly: every channel and side read on its own by scipy's
    bilinear interpolation (edges replicated)."""
    step = 0.5 if radius <= 4 * scale else 1.0
    offsets = np.arange(-radius, radius + step / 2, step, dtype=np.float32)
    side = (half_width + 1.5 * max(scale, 0.5))[:, None, None]
    n = normals[:, None, :]
    base = points[:, None, :] + offsets[None, :, None] * n
    best = np.full(base.shape[:2], -np.inf)
    for channel in cv2.split(image.astype(np.float64)):
        c, left, right = (map_coordinates(channel, [m[..., 1], m[..., 0]], order=1,
                                          mode="nearest")
                          for m in (base, base - side * n, base + side * n))
        asymmetry = 0.5 * np.abs(left - right)
        bright = np.minimum(c - left, c - right) - asymmetry
        dark = np.minimum(left - c, right - c) - asymmetry
        best = np.maximum(best, np.maximum(bright, dark))
    return best.max(axis=1)


@pytest.mark.parametrize("radius", [12.0, 4.0, 1.5])
def test_the_ridge_search_equals_a_per_channel_reference(frame, radius):
    image, truth = frame
    search = LineSearch(image)
    _, points, normals, half = search.visible(_perturbed(truth, 4.0), 30.0)
    assert len(points) > 100
    _, contrast = search.ridges(points, normals, half, radius)
    np.testing.assert_allclose(
        contrast, _reference_ridges(image, points, normals, half, radius, search.scale),
        atol=1e-3)
    # the scores' contrast-only search finds the same contrasts
    np.testing.assert_array_equal(search.contrasts(points, normals, half, radius), contrast)


def test_the_ridge_search_reads_the_image_channels_and_nothing_else(frame):
    """A grey image searches as its three-channel copy, and nothing but the channels answers
    (a step edge, which no channel sees as a ridge, keeps a negative contrast, not zero)."""
    image, truth = frame
    _, points, normals, half = LineSearch(image).visible(_perturbed(truth, 4.0), 30.0)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    for radius in (12.0, 1.5):
        a = LineSearch(grey).ridges(points, normals, half, radius)
        b = LineSearch(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)).ridges(points, normals, half,
                                                                         radius)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    with pytest.raises(InputError, match=r"image: expected .* got shape \(540, 960, 2\)"):
        LineSearch(np.zeros((540, 960, 2), np.uint8))
    step = np.zeros((540, 960, 3), np.uint8)
    step[:, 480:] = 200
    across = np.tile([[1.0, 0.0]], (5, 1))
    at = np.column_stack([np.full(5, 480.0), np.linspace(100, 400, 5)])
    assert (LineSearch(step).contrasts(at, across, np.full(5, 2.0), 1.5) < 0).all()


def test_visible_samples_are_in_view_with_unit_normals_across_their_lines(frame):
    image, truth = frame
    H = normalized_homography(truth.floor_homography)
    search = LineSearch(image)
    idx, points, normals, half = search.visible(H, 10.0)
    assert len(idx) > 100 and (half > 0.25).all()
    assert ((points > 10) & (points < np.array(SIZE) - 11)).all()
    np.testing.assert_allclose(points, cv2.perspectiveTransform(
        search.X[idx][None], H)[0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    # the projected tangent, by finite differences along the court line, is ⊥ the normal
    ahead = cv2.perspectiveTransform((search.X[idx] + 0.01 * search.T[idx])[None], H)[0]
    tangent = (ahead - points) / np.linalg.norm(ahead - points, axis=1, keepdims=True)
    assert np.abs(np.sum(tangent * normals, axis=1)).max() < 1e-4
    # the half width is the line's half width in pixels: the court normal's image length
    across = cv2.perspectiveTransform((search.X[idx] + 0.01 * np.column_stack(
        [-search.T[idx, 1], search.T[idx, 0]]))[None], H)[0]
    np.testing.assert_allclose(half, 0.5 * search.court.line_width_cm * np.linalg.norm(
        across - points, axis=1) / 0.01, rtol=1e-3)


def test_many_homographies_are_searched_together_as_each_alone(frame):
    """Voting scores all its hypotheses in one pass: every member gets what it would alone,
    in order, also around one with no sample in view."""
    image, truth = frame
    search = LineSearch(image)
    H = normalized_homography(truth.floor_homography)
    away = np.array([[1, 0, 5000.0], [0, 1, 0], [0, 0, 1]]) @ H  # everything out of view
    # shrunk 5×: the whole court in view, but half of its lines too thin to search
    shrunk = np.array([[0.2, 0, 0.8 * 480], [0, 0.2, 0.8 * 270], [0, 0, 1]]) @ H
    Hs = [H, away, _perturbed(truth, 6.0), shrunk, _perturbed(truth, 12.0, seed=3)]
    together = search.visible_many(np.stack(Hs), 20.0)
    assert len(together[1][0]) == 0 and all(len(t[0]) > 100 for t in together[::2])
    assert len(together[3][0]) < 0.6 * len(search.X)
    for both, H_one in zip(together, Hs):
        for a, b in zip(both, search.visible_many(H_one[None], 20.0)[0]):
            np.testing.assert_array_equal(a, b)
    scores = search.scores(Hs, 6.0, every=3)
    assert scores == [search.scores([H_one], 6.0, every=3)[0] for H_one in Hs]
    assert scores[1] == (0.0, 0) and scores[0][0] > scores[4][0]
