"""Heatmap → keypoint decoders (kalicalib.keypoints)."""

from __future__ import annotations

import numpy as np
import pytest

from kalicalib.datasets.targets import draw_targets
from kalicalib.errors import InputError
from kalicalib.heatmaps import heatmap_to_image_px
from kalicalib.registration.keypoints import decode_keypoints, softmax

H_HM, W_HM = 34, 60


def _blob_logits(centres_hm, peak=12.0, sigma=1.2, far_logit=-10.0,
                 n_background=1) -> np.ndarray:
    """Network-like logits: a Gaussian bump per keypoint channel over ``far_logit``, and a
    flat background at ``peak / 2``."""
    vv, uu = np.mgrid[0:H_HM, 0:W_HM]
    logits = [far_logit + (peak - far_logit)
              * np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * sigma ** 2))
              for u, v in centres_hm]
    logits += [np.full((H_HM, W_HM), peak / 2)] * n_background
    return np.array(logits, np.float32)


@pytest.mark.parametrize("method", ["argmax", "channel"])
def test_symmetric_blobs_decode_to_their_centres(method):
    centres = np.array([[10.3, 7.8], [40.55, 20.2], [25.0, 16.5]])
    probs = softmax(_blob_logits(centres))
    kp = decode_keypoints(probs, 3, method=method)
    assert kp.detected.all() and not kp.touches_border.any()
    # the softmax plateau is sampled at whole cells: measured 0.10 (argmax) and 0.13
    # (channel) cells off at worst here
    assert np.abs(kp.points_hm - centres).max() < 0.15
    assert np.all((kp.scores > 0.5) & (kp.scores <= 1))


def test_argmax_decoder_ignores_diffuse_mass_the_channel_decoder_averages():
    """Measured: with a 0.25 % probability floor over the whole map (far logits level with
    the background's − 6, a weakly trained network), the paper's whole-channel centre of
    mass is pulled ~14 cells toward the map centre; the argmax region stays within 0.15."""
    centre = np.array([[6.2, 5.7]])
    probs = softmax(_blob_logits(centre, far_logit=0.0))
    channel = decode_keypoints(probs, 1, method="channel").points_hm[0]
    argmax = decode_keypoints(probs, 1, method="argmax").points_hm[0]
    assert np.linalg.norm(argmax - centre[0]) < 0.15
    assert np.linalg.norm(channel - centre[0]) > 3.0


@pytest.mark.parametrize("method", ["argmax", "channel"])
def test_disk_targets_round_trip_through_the_pixel_convention(method):
    """Targets drawn at image pixels decode back to those pixels (no half-pixel shift)."""
    image_size = (W_HM * 4, H_HM * 4)
    points = np.array([[30.3, 30.7], [100.2, 40.9], [200.6, 100.1], [60.0, 110.4],
                       [150.5, 70.5], [210.2, 30.2]])
    target, complete = draw_targets(points, np.ones(6, bool), image_size, 7, radius_hm=2.5)
    assert complete.all()
    kp = decode_keypoints(target, 6, method=method)
    decoded = heatmap_to_image_px(kp.points_hm)
    # a disk of whole cells around a sub-cell centre is quantised: < 0.5 cell = 2 px
    assert np.abs(decoded - points).max() < 2.0
    assert np.abs(decoded - points).mean() < 0.8


@pytest.mark.parametrize("method", ["argmax", "channel"])
def test_blob_cut_by_the_border_is_flagged(method):
    centres = np.array([[0.4, 15.0], [30.0, 15.0], [30.0, H_HM - 1.2]])
    kp = decode_keypoints(softmax(_blob_logits(centres)), 3, method=method)
    assert kp.touches_border.tolist() == [True, False, True]
    assert kp.points_hm[0, 0] > 0.4  # the cut moves the centre of mass inward


@pytest.mark.parametrize("method", ["argmax", "channel"])
def test_empty_channels_are_not_detected(method):
    probs = np.zeros((4, H_HM, W_HM), np.float32)
    probs[-1] = 1.0
    probs[1, 10:13, 20:23] = 0.9
    probs[-1, 10:13, 20:23] = 0.1
    kp = decode_keypoints(probs, 3, method=method)
    assert kp.detected.tolist() == [False, True, False]
    assert np.isnan(kp.points_hm[[0, 2]]).all()
    np.testing.assert_allclose(kp.points_hm[1], [21, 11], atol=1e-6)


def _argmax_reference(p: np.ndarray, n: int, window: int = 12, border: float = 0.5):
    """The argmax decoder written plainly, one keypoint at a time: (points, scores, touches)."""
    labels = p.argmax(axis=0)
    h, w = labels.shape
    points, scores, touches = np.full((n, 2), np.nan), np.zeros(n), np.zeros(n, bool)
    for k in range(n):
        won = labels == k
        if not won.any():
            continue
        pv, pu = np.unravel_index(np.argmax(np.where(won, p[k], -1.0)), won.shape)
        v0, v1, u0, u1 = max(pv - window, 0), min(pv + window + 1, h), max(pu - window, 0), \
            min(pu + window + 1, w)
        cells = np.where(won[v0:v1, u0:u1], p[k, v0:v1, u0:u1], 0.0).astype(float)
        vv, uu = np.mgrid[v0:v1, u0:u1]
        points[k] = [(cells * uu).sum() / cells.sum(), (cells * vv).sum() / cells.sum()]
        scores[k] = p[k, pv, pu]
        edge = [cells[0] if v0 == 0 else 0, cells[-1] if v1 == h else 0,
                cells[:, 0] if u0 == 0 else 0, cells[:, -1] if u1 == w else 0]
        touches[k] = max(np.max(e) for e in edge) >= border * scores[k]
    return points, scores, touches


@pytest.mark.parametrize("shape", [(34, 60), (10, 14)])  # (10, 14): windows past both borders
def test_the_argmax_decoder_matches_a_plain_per_keypoint_loop(shape):
    rng = np.random.default_rng(5)
    n = 12
    for _ in range(5):
        logits = rng.normal(0, 1.5, (n + 1, *shape)).astype(np.float32)
        logits[-1] += 2.0
        for k in range(n):  # peaks anywhere, corners and edges included
            v, u = rng.integers(0, shape[0]), rng.integers(0, shape[1])
            logits[k, v, u] += 8.0
        probs = softmax(logits)
        kp = decode_keypoints(probs, n, method="argmax", min_score=0.0)
        points, scores, touches = _argmax_reference(probs, n)
        np.testing.assert_allclose(kp.points_hm, points, rtol=0, atol=1e-5)  # float32 sums
        np.testing.assert_allclose(kp.scores, scores, rtol=0, atol=1e-7)
        assert kp.touches_border.tolist() == (touches & kp.detected).tolist()


def test_bad_inputs_raise_one_line_errors():
    probs = np.ones((3, 8, 8), np.float32) / 3
    with pytest.raises(InputError, match="decoder: method"):
        decode_keypoints(probs, 2, method="mean")
    with pytest.raises(InputError, match="heatmaps: 3 channels"):
        decode_keypoints(probs, 3)
    with pytest.raises(InputError, match="heatmaps: expected shape"):
        decode_keypoints(probs[0], 2)
