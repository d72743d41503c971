"""The likelihood of a camera under the heatmaps, its global search and the chooser."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import draw_targets, frame_targets
from kalicalib.metric import pairwise_errors_cm, per_image_errors_cm
from kalicalib.registration import RegistrationConfig
from kalicalib.registration.choose import SUPPORT_MIN
from kalicalib.registration.climb import ClimbProblem, climb
from kalicalib.registration.dictionary import (DICTIONARY_SEED, DICTIONARY_SIZE, draw_homographies,
                                               load_dictionary, normalised_from_image)
from kalicalib.registration.likelihood import (KEYPOINT_FLOOR, PROB_FLOOR, LikelihoodMaps, disk_kernel,
                                               heatmap_from_image, project_floor)
from kalicalib.registration.postprocess import register_heatmaps
from kalicalib.registration.search import SearchConfig, _best_neighbour, prepared_for
from kalicalib.synthetic import SyntheticRenderer
from kalicalib.synthetic.poses import PoseSampler
from kalicalib.views import crop_matrix

SIZE = (960, 540)
INPUT = (480, 272)
BLACK = np.zeros((540, 960, 3), np.uint8)  # no painted lines: the heatmaps alone decide


def _views(n: int, seed: int = 7) -> list[Camera]:
    sampler = PoseSampler(seed)  # the product's sampler: another seed than the dictionary's
    return [sampler.view(i).camera for i in range(n)]


def _targets(camera: Camera) -> np.ndarray:
    return frame_targets(camera.resized(INPUT), PAPER_GRID, INPUT)["target"]


def _oracle(camera: Camera, peak: float = 0.9) -> np.ndarray:
    """Heatmaps a perfect network would give: its disk targets, softened as a network's
    outputs are (a one-cell blur)."""
    t = _targets(camera)
    t = np.stack([cv2.GaussianBlur(c, (0, 0), 0.7) for c in t])
    p = peak * t + (1 - peak) / t.shape[0]
    return (p / p.sum(0)).astype(np.float32)


def _error_cm(reg, camera: Camera) -> float:
    return float(per_image_errors_cm(reg.camera.P[None], camera.P[None])[0])


def _register(probs, config=RegistrationConfig(), experts=None):
    return register_heatmaps(probs, PAPER_GRID, SIZE, config, image_bgr=BLACK, experts=experts)


def test_score_is_the_cross_entropy_ratio_of_the_disk_targets():
    """(c) On a small case (keypoints on cell centres, disks apart) the score is exactly the
    training cross-entropy of the all-background target minus that of the disk targets."""
    rng = np.random.default_rng(0)
    k, h, w = 5, 17, 30
    logits = rng.normal(size=(k + 1, h, w)) * 3
    p = np.exp(logits) / np.exp(logits).sum(0)
    cells = np.array([[3, 3], [10, 4], [20, 8], [26, 13], [5, 13]], float)
    targets, _ = draw_targets(cells * 4 + 1.5, np.ones(k, bool), (w * 4, h * 4), k + 1)
    background = np.zeros_like(targets)
    background[-1] = 1
    logp = np.log(np.maximum(p, 1e-6))
    brute = (targets * logp).sum() - (background * logp).sum()  # −CE(T) − (−CE(background))
    maps = LikelihoodMaps.from_probs(p, k)
    assert maps.score_points(cells[None], keypoint_floor=-np.inf)[0] == pytest.approx(
        brute, rel=1e-5)
    # a keypoint outside the heatmap draws no disk: it adds nothing
    outside = cells.copy()
    outside[0] = (-5, 3)
    assert maps.score_points(outside[None], keypoint_floor=-np.inf)[0] == pytest.approx(
        brute - (targets[0] * (logp[0] - logp[-1])).sum(), rel=1e-5)


def test_score_of_a_camera_matches_rendered_targets():
    """A camera's score against the cross-entropy ratio of its rendered disk targets, on
    smooth heatmaps (the bilinear read between cell centres is then close)."""
    camera = _views(1, seed=3)[0]
    h, w = INPUT[1] // 4, INPUT[0] // 4
    yy, xx = np.mgrid[0:h, 0:w]
    p = np.empty((PAPER_GRID.n_channels, h, w))
    for c in range(PAPER_GRID.n_channels):
        p[c] = 1 + 0.5 * np.sin(xx / 9 + c) * np.cos(yy / 7 - c) + 0.3 * (c % 3)
    p /= p.sum(0)
    t = _targets(camera)
    logp = np.log(p)
    terms = t[:-1] * (logp[:-1] - logp[-1])
    maps = LikelihoodMaps.from_probs(p, PAPER_GRID.n_keypoints)
    score = maps.score_homographies(camera.floor_homography, PAPER_GRID, SIZE,
                                    keypoint_floor=-np.inf)[0]
    # off cell centres and where disks overlap the two differ a little
    assert abs(score - terms.sum()) < 0.05 * np.abs(terms).sum()


def test_scoring_is_vectorised_and_agrees_with_one_by_one():
    camera = _views(1)[0]
    maps = LikelihoodMaps.from_probs(_oracle(camera), PAPER_GRID.n_keypoints)
    dictionary = load_dictionary(PAPER_GRID)
    H = dictionary.homographies_px(SIZE, np.arange(50))
    together = maps.score_homographies(H, PAPER_GRID, SIZE)
    alone = [maps.score_homographies(h, PAPER_GRID, SIZE)[0] for h in H]
    np.testing.assert_allclose(together, alone, rtol=1e-6)


def test_homography_scores_are_the_point_scores_of_their_projections():
    """score_homographies (masks by arithmetic) against score_points over project_floor
    (masks by assignment), on cameras with keypoints outside the heatmap, behind the
    camera, and a homography of the opposite sign."""
    camera = _views(1)[0]
    maps = LikelihoodMaps.from_probs(_oracle(camera), PAPER_GRID.n_keypoints)
    H = load_dictionary(PAPER_GRID).homographies_px(SIZE, np.arange(200))
    tilted = camera.floor_homography @ np.array([[1, 0, 0], [0, 1, 0], [0, -1e-3, 1.0]])
    H = np.concatenate([H, -H[:3], [tilted], [camera.floor_homography]])
    to_cells = heatmap_from_image(SIZE, maps.input_size, maps.stride)
    cells = project_floor(to_cells @ H, PAPER_GRID.grid_points_cm)
    behind = np.isnan(cells[..., 0])
    outside = ~behind & ((cells < -0.5) | (cells > np.array(maps.shape_hm) - 0.5)).any(-1)
    assert behind.any() and outside.any() and (~behind & ~outside).any()
    for floor in (-np.inf, -3.0):
        np.testing.assert_allclose(maps.score_homographies(H, PAPER_GRID, SIZE, floor),
                                   maps.score_points(cells, keypoint_floor=floor),
                                   rtol=1e-4, atol=1e-3)


def test_maps_of_a_wide_heatmap_are_the_disk_integrated_log_ratio():
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.full(PAPER_GRID.n_channels, 0.1), size=(20, 200)).transpose(2, 0, 1)
    maps = LikelihoodMaps.from_probs(p.astype(np.float32), PAPER_GRID.n_keypoints)
    floored = np.log(np.maximum(p.astype(np.float32), PROB_FLOOR))
    ratio = floored[:PAPER_GRID.n_keypoints] - floored[-1]
    expected = np.stack([cv2.filter2D(r, -1, disk_kernel(), borderType=cv2.BORDER_CONSTANT)
                         for r in ratio])
    np.testing.assert_allclose(maps.maps, expected, atol=1e-3)
    assert maps.input_size == (200 * maps.stride, 20 * maps.stride)


def _bilinear(m: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(h, w) map read bilinearly at cells (x, y), within the outer cell centres."""
    x0 = np.minimum(np.floor(x).astype(int), m.shape[1] - 2)
    y0 = np.minimum(np.floor(y).astype(int), m.shape[0] - 2)
    fx, fy = x - x0, y - y0
    return ((1 - fx) * (1 - fy) * m[y0, x0] + fx * (1 - fy) * m[y0, x0 + 1]
            + (1 - fx) * fy * m[y0 + 1, x0] + fx * fy * m[y0 + 1, x0 + 1])


def test_climb_terms_read_the_maps_and_numpys_gradient_of_them():
    """A climb's residual per keypoint is sqrt(2 (C − L)) of its bilinear map read, and its
    Jacobian the chain rule through the bilinear read of ``np.gradient``'s slopes; keypoints
    outside the heatmap read 0 and those below the floor read the floor, both pulling nowhere."""
    rng = np.random.default_rng(1)
    camera = _views(1)[0]
    H_nu = normalised_from_image(SIZE) @ camera.floor_homography
    h, w = INPUT[1] // 4, INPUT[0] // 4
    m = np.stack([cv2.GaussianBlur(c, (0, 0), 2.0) for c in
                  rng.normal(0, 30, (PAPER_GRID.n_keypoints, h, w)).astype(np.float32)])
    maps = LikelihoodMaps(m, INPUT)
    for floor in (-np.inf, -3.0):
        problem = ClimbProblem([maps], PAPER_GRID, H_nu, floor)
        theta = problem.theta0
        r, J = problem.residuals(theta), problem.jacobian(theta)
        cells = project_floor(heatmap_from_image(SIZE, INPUT) @ camera.floor_homography,
                              PAPER_GRID.grid_points_cm)[0]
        inside = np.all((cells >= -0.5) & (cells < np.array([w, h]) - 0.5), axis=1)
        assert 10 < inside.sum() < PAPER_GRID.n_grid  # some keypoints fall outside
        x, y = np.clip(cells[:, 0], 0, w - 1), np.clip(cells[:, 1], 0, h - 1)
        k = np.arange(PAPER_GRID.n_grid)
        value = np.where(inside, [_bilinear(m[i], x[i:i + 1], y[i:i + 1])[0] for i in k], 0.0)
        pulled = inside & (value >= floor)
        value = np.where(inside, np.maximum(value, floor), 0.0)
        ceiling = maps.ceiling(PAPER_GRID.n_grid)
        np.testing.assert_allclose(r, np.sqrt(2 * np.maximum(ceiling - value, 0.5)), rtol=1e-5)
        assert floor == -np.inf or (~pulled & inside).any()
        assert np.all(J[~pulled] == 0) and np.all(np.abs(J[pulled]).sum(1) > 0)
        # the slopes' bilinear reads, by the chain rule: compare with central differences of
        # the residuals in θ on the bilinear read of np.gradient's maps
        gx = np.array([_bilinear(np.gradient(m[i], axis=1), x[i:i + 1], y[i:i + 1])[0]
                       for i in k])
        gy = np.array([_bilinear(np.gradient(m[i], axis=0), x[i:i + 1], y[i:i + 1])[0]
                       for i in k])
        eps = 1e-7
        for j in range(8):  # dθ_j moves the projections; the read slopes say how values move
            step = np.zeros(8)
            step[j] = eps
            Hp = problem.homography_nu(theta + step)
            Hm = problem.homography_nu(theta - step)
            to_cells = heatmap_from_image(SIZE, INPUT) @ np.linalg.inv(normalised_from_image(SIZE))
            dp = (project_floor(to_cells @ Hp, PAPER_GRID.grid_points_cm)[0]
                  - project_floor(to_cells @ Hm, PAPER_GRID.grid_points_cm)[0]) / (2 * eps)
            dvalue = gx * dp[:, 0] + gy * dp[:, 1]
            expected = np.where(pulled, -dvalue / r, 0.0)
            np.testing.assert_allclose(J[:, j], expected, rtol=1e-4,
                                       atol=1e-6 * np.abs(expected).max())


def test_a_wide_soft_map_is_the_full_resolution_blur_read_on_coarser_cells():
    probs = _oracle(_views(1)[0])
    maps = LikelihoodMaps.from_probs(probs, PAPER_GRID.n_keypoints)
    sigma = 4.0
    soft = maps.soft(sigma)
    assert soft.stride == 4 * maps.stride and soft.input_size == maps.input_size
    h, w = probs.shape[1:]
    cells = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2)
    coarse = (cells + 0.5) * maps.stride / soft.stride - 0.5  # the same image points
    for k in np.flatnonzero(probs[:PAPER_GRID.n_keypoints].max(axis=(1, 2)) > 0.5)[:6]:
        full = cv2.GaussianBlur(probs[k], (0, 0), sigma) * 2 * np.pi * sigma ** 2
        x, y = soft.lookup_coordinates(coarse[None, :, 0], coarse[None, :, 1], [k])
        read = soft.sum_lookups(x, y).reshape(h, w)
        # bilinear reads of a one-coarse-cell blur lose up to a fifth of a peak between cells
        assert np.abs(read - full).max() < 0.25 * full.max(), k
        peak_full = np.unravel_index(full.argmax(), full.shape)
        peak_read = np.unravel_index(read.argmax(), read.shape)
        assert np.hypot(*np.subtract(peak_full, peak_read)) <= 1.5, k


def test_truth_is_the_maximum_over_the_dictionary():
    """(b) On oracle heatmaps the true camera scores above every dictionary camera."""
    dictionary = load_dictionary(PAPER_GRID)
    H = dictionary.homographies_px(SIZE)
    for camera in _views(4):
        maps = LikelihoodMaps.from_probs(_oracle(camera), PAPER_GRID.n_keypoints)
        truth = maps.score_homographies(camera.floor_homography, PAPER_GRID, SIZE)[0]
        assert truth > SUPPORT_MIN
        assert truth > maps.score_homographies(H, PAPER_GRID, SIZE).max()


def test_the_scan_reads_the_dictionary_as_the_scores_do():
    """The scan's lookups (every other grid keypoint) are the homography scores on those
    keypoints, unfloored, read in exact bilinear arithmetic; a subset of entries scores the
    same as the whole scan at those entries."""
    camera = _views(1)[0]
    maps = LikelihoodMaps.from_probs(_oracle(camera), PAPER_GRID.n_keypoints).soft(4.0)
    prepared = prepared_for(PAPER_GRID, maps)
    every = prepared.scores(maps)
    index = np.array([5, 17, 4000, 23999, 12])
    np.testing.assert_array_equal(prepared.scores(maps, index), every[index])
    H = prepared.dictionary.homographies_px(SIZE, index)
    np.testing.assert_allclose(prepared.scores_of(maps, H, PAPER_GRID, SIZE), every[index],
                               rtol=1e-4, atol=1e-3)
    cells = project_floor(heatmap_from_image(SIZE, maps.input_size, maps.stride) @ H,
                          PAPER_GRID.grid_points_cm[prepared.keypoints])
    w, h = maps.shape_hm
    expected = []
    for entry in cells:
        total = 0.0
        for k, (x, y) in zip(prepared.keypoints, entry):
            if np.isfinite(x) and -0.5 <= x < w - 0.5 and -0.5 <= y < h - 0.5:
                total += _bilinear(maps.maps[k], np.clip([x], 0, w - 1), np.clip([y], 0, h - 1))[0]
        expected.append(total)
    np.testing.assert_allclose(every[index], expected, rtol=1e-4, atol=1e-3)


def test_dictionary_is_the_shipped_drawing():
    """The shipped asset is what the sampler draws with the recorded seed and size."""
    dictionary = load_dictionary(PAPER_GRID)
    assert (dictionary.seed, dictionary.size) == (DICTIONARY_SEED, DICTIONARY_SIZE)
    assert len(dictionary) > 1.9 * DICTIONARY_SIZE  # each view and its mirror
    np.testing.assert_allclose(draw_homographies(size=5), dictionary.homographies[:10],
                               rtol=1e-5, atol=1e-7)


def test_false_peaks_on_a_third_of_the_channels_are_outvoted():
    """(a) Oracle heatmaps with 30 % of the keypoint channels given a strong false peak
    elsewhere: the true camera within 2 cm."""
    rng = np.random.default_rng(5)
    for camera in _views(3, seed=11):
        p = _oracle(camera)
        for k in rng.choice(PAPER_GRID.n_grid, int(0.3 * PAPER_GRID.n_grid), replace=False):
            y, x = rng.integers(3, p.shape[1] - 3), rng.integers(3, p.shape[2] - 3)
            p[k, y - 2:y + 3, x - 2:x + 3] += 3.0
        p /= p.sum(0)
        reg = _register(p)
        assert reg.ok
        assert _error_cm(reg, camera) < 2.0


def test_mirror_ambiguous_view_is_unsure():
    """(d) A tight view of one key whose heatmaps support it and its mirror alike is
    reported with low confidence; the same view read unambiguously is sure."""
    raw = _views(1, seed=2)[0]
    A = crop_matrix(raw, np.array([300.0, 750.0]), 150.0, SIZE)  # the left key, tight
    camera = raw.transformed(A, SIZE)
    mirror = camera.flipped(PAPER_GRID.court.length_cm, SIZE[0])
    image = SyntheticRenderer(seed=4).render_camera(camera, 0).image  # painted lines
    clear = register_heatmaps(_oracle(camera), PAPER_GRID, SIZE, image_bgr=image)
    both = 0.5 * (_targets(camera) + _targets(mirror))
    ambiguous = 0.9 * both + 0.1 / both.shape[0]
    unsure = register_heatmaps((ambiguous / ambiguous.sum(0)).astype(np.float32), PAPER_GRID,
                               SIZE, image_bgr=image)
    assert clear.ok and clear.confidence > 0.5
    assert unsure.confidence < 0.25
    assert unsure.confidence < 0.5 * clear.confidence


def test_two_experts_failing_on_different_halves_are_recovered():
    """(e) Expert A reads the truth on one half of the channels and a decoy camera on the
    other; expert B the other way round with another decoy. Alone each fails; pooled (their
    scores add) the truth wins."""
    truth, decoy_a, decoy_b = _views(3, seed=31)
    half = np.zeros(PAPER_GRID.n_channels, bool)
    half[: PAPER_GRID.n_grid // 2] = True
    half[PAPER_GRID.n_grid:] = True

    def expert(good, decoy, strong=0.95, weak=0.6):
        t, d = _targets(truth), _targets(decoy)
        mix = np.where(good[:, None, None], weak * t, strong * d)
        mix[-1] = 0
        mix[-1] = np.clip(1 - mix[:-1].sum(0), 0.01, 1)
        mix += 1e-3
        return (mix / mix.sum(0)).astype(np.float32)

    pa, pb = expert(half, decoy_a), expert(~half, decoy_b)
    alone_a, alone_b = _register(pa), _register(pb)
    assert _error_cm(alone_a, truth) > 50 and _error_cm(alone_b, truth) > 50
    maps_b = LikelihoodMaps.from_probs(pb, PAPER_GRID.n_keypoints)
    pooled = _register(pa, experts=[maps_b])
    assert _error_cm(pooled, truth) < 5.0


def test_no_search_keeps_voting_and_reports_no_choice():
    camera = _views(1)[0]
    reg = _register(_oracle(camera), RegistrationConfig(search=SearchConfig(enabled=False)))
    assert reg.ok and reg.choice is None
    assert _error_cm(reg, camera) < 2.0
    on = _register(_oracle(camera))
    assert on.choice is not None and on.choice["candidates"] >= 1
    assert "choice" in on.to_dict()


def test_unsupported_heatmaps_fall_back():
    """Heatmaps that see no keypoint anywhere support no camera: the fallback."""
    p = np.full((PAPER_GRID.n_channels, INPUT[1] // 4, INPUT[0] // 4), 1e-4, np.float32)
    p[-1] = 1.0
    p /= p.sum(0)
    reg = _register(p)
    assert not reg.ok


def test_project_floor_marks_points_behind_the_camera():
    H = np.array([[1.0, 0, 0], [0, 1, 0], [0.001, 0, 1]])
    out = project_floor(H, np.array([[0.0, 0], [-2000.0, 0]]))
    assert np.isfinite(out[0, 0]).all() and np.isnan(out[0, 1]).all()


def test_search_config_is_checked():
    with pytest.raises(Exception, match="switch_ratio"):
        SearchConfig(switch_ratio=0.5)
    assert dataclasses.replace(SearchConfig(), starts=1).starts == 1


def test_a_start_moves_to_the_neighbour_the_heatmaps_prefer():
    """A start 3 m and a zoom step off the truth is moved onto it before its climbs; with no
    neighbours it stays where it was."""
    config = SearchConfig()
    norm = normalised_from_image(SIZE)
    for camera in _views(2, seed=13):
        maps = LikelihoodMaps.from_probs(_oracle(camera), PAPER_GRID.n_keypoints)
        coarse = [maps.soft(config.scan_sigma_hm)]
        prepared = [prepared_for(PAPER_GRID, coarse[0])]
        truth_nu = norm @ camera.floor_homography
        z = config.neighbour_zooms[-1]
        unzoom = np.array([[1 / z, 0, 0.5 * (1 - 1 / z)], [0, 1 / z, 0.5 * (1 - 1 / z)],
                           [0, 0, 1.0]])
        start = unzoom @ truth_nu @ np.array([[1, 0, -300.0], [0, 1, 0], [0, 0, 1]])

        def off_cm(H_nu):
            H = np.linalg.solve(norm, H_nu)
            P = np.concatenate([H[:, :2], np.zeros((3, 1)), H[:, 2:]], axis=1)
            return float(per_image_errors_cm(P[None], camera.P[None], *SIZE)[0])

        assert off_cm(start) > 100
        moved = _best_neighbour(start, prepared, coarse, PAPER_GRID, SIZE, config)
        assert off_cm(moved) < 1.0
        alone = dataclasses.replace(config, neighbour_shifts_cm=(), neighbour_zooms=())
        assert off_cm(_best_neighbour(start, prepared, coarse, PAPER_GRID, SIZE, alone)) > 100


def test_a_climb_from_a_start_off_the_truth_reaches_it():
    """Levenberg–Marquardt on the likelihood of oracle heatmaps: a start 30 cm off the truth
    (a floor shift and a 4 % zoom) ends within 12 cm of it (a climb that returned its start,
    e.g. because the solver overwrote the start's residuals, stays 30 cm off)."""
    camera = _views(1)[0]
    maps = LikelihoodMaps.from_probs(_oracle(camera), PAPER_GRID.n_keypoints)
    norm = normalised_from_image(SIZE)
    shift = np.array([[1.0, 0, 40.0], [0, 1, -25.0], [0, 0, 1]])
    zoom = np.array([[1.04, 0, -0.02], [0, 1.04, -0.02], [0, 0, 1]])
    start = zoom @ norm @ camera.floor_homography @ shift

    def off_cm(H_nu):
        H = np.linalg.solve(norm, H_nu)
        P = np.stack([np.c_[M[:, :2], np.zeros(3), M[:, 2]] for M in (H, camera.floor_homography)])
        return float(pairwise_errors_cm(P, *SIZE)[0, 1])

    H = climb(start, [maps.soft(1.0)], PAPER_GRID, 15)
    H = climb(H, [maps], PAPER_GRID, 15, KEYPOINT_FLOOR)
    assert off_cm(start) > 30 and off_cm(H) < 12
