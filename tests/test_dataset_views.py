"""Challenge views: crop geometry, per-key / per-epoch seeding and both distortion modes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from helpers import fixture_camera, write_kaggle_fixture

from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.base import Frame
from kalicalib.datasets.challenge_views import (
    ChallengeViews,
    cut_challenge_view,
    cut_undistorted_view,
    sample_view_matrix,
)
from kalicalib.datasets.dsr import DeepSportDataset
from kalicalib.errors import InputError
from kalicalib.views import px_per_m_at

RAW_SIZE = (1228, 1027)  # half the common 2456×2054, to keep tests fast


def raw_camera(kc=(-0.1, 0.02, 0.0, 0.0, 0.0)) -> Camera:
    cam = Camera.look_at([1420, 3300, -1000], [900, 700, 0], focal_px=900.0,
                         image_size=RAW_SIZE, roll_deg=2.0)
    return Camera(cam.K, cam.R, cam.T, np.asarray(kc, float), RAW_SIZE)


def _apply(A, points):
    return points @ A[:2, :2].T + A[:2, 2]


@pytest.mark.parametrize("kc", [(0, 0, 0, 0, 0), (-0.1, 0.02, 0.001, -0.002, 0.0)])
def test_crop_camera_equals_cropped_projections(kc):
    camera = raw_camera(kc)
    rng = np.random.default_rng(3)
    for _ in range(10):
        A = sample_view_matrix(camera, rng)
        view_camera = camera.transformed(A, (960, 540))
        orig, ok = camera.world_to_image(PAPER_GRID.points_cm)
        moved, ok2 = view_camera.world_to_image(PAPER_GRID.points_cm)
        assert np.array_equal(ok, ok2)
        assert np.abs(moved[ok] - _apply(A, orig[ok])).max() < 0.01


def test_sampled_views_follow_the_challenge_ranges():
    camera = raw_camera((0, 0, 0, 0, 0))
    rng = np.random.default_rng(0)
    for _ in range(20):
        A = sample_view_matrix(camera, rng)
        view = camera.transformed(A, (960, 540))
        centre_cm, valid = view.image_to_floor([[479.5, 269.5]])
        assert valid[0]
        x, y = centre_cm[0]
        assert 375 - 1e-6 <= y <= 1125 + 1e-6 and -1 <= x <= 2801
        assert 40 - 1e-6 <= px_per_m_at(view, (x, y)) <= 120 + 1e-6


def _coordinate_image(camera: Camera) -> np.ndarray:
    """Float image whose pixels hold their own undistorted normalised coordinates."""
    w, h = camera.image_size
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
    normalised = cv2.undistortPoints(pts, camera.K, camera.kc).reshape(h, w, 2)
    return np.dstack([normalised, np.zeros((h, w))]).astype(np.float32)


def _view_error(view: np.ndarray, view_camera: Camera) -> float:
    h, w = view.shape[:2]
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    expected = np.stack([(uu - view_camera.K[0, 2]) / view_camera.K[0, 0],
                         (vv - view_camera.K[1, 2]) / view_camera.K[1, 1]], axis=2)
    inner = (slice(20, h - 20), slice(20, w - 20))
    return float(np.abs(view[..., :2][inner] - expected[inner]).max() * view_camera.K[0, 0])


def test_undistort_mode_is_exact_and_challenge_mode_keeps_the_lens():
    camera = raw_camera()
    image = _coordinate_image(camera)
    frame = Frame(image=image, camera=camera, key="k")
    for A in (np.array([[1.4, 0, -300], [0, 1.4, -500], [0, 0, 1.0]]),  # zoom in on a corner
              np.array([[0.45, 0, -50], [0, 0.45, -100], [0, 0, 1.0]])):  # pyramid path
        undistorted = cut_challenge_view(frame, A, (480, 270), distortion="undistort")
        assert not undistorted.camera.has_distortion
        assert _view_error(undistorted.image, undistorted.camera) < 0.1  # px
        quirk = cut_challenge_view(frame, A, (480, 270), distortion="challenge")
        assert not quirk.camera.has_distortion
        np.testing.assert_allclose(quirk.camera.K, undistorted.camera.K)
        assert _view_error(quirk.image, quirk.camera) > 5.0  # the raw lens is still there


def test_undistorted_view_keeps_grid_points():
    camera = raw_camera()
    A = sample_view_matrix(camera.without_distortion(), np.random.default_rng(1))
    image = np.zeros((RAW_SIZE[1], RAW_SIZE[0], 3), np.uint8)
    view, view_camera = cut_undistorted_view(image, camera, A, (960, 540))
    assert view.shape == (540, 960, 3)
    np.testing.assert_allclose(view_camera.K, A @ camera.K)
    np.testing.assert_array_equal(view_camera.R, camera.R)


def test_views_of_the_dataset(tmp_path):
    write_kaggle_fixture(tmp_path)
    val = ChallengeViews(DeepSportDataset(tmp_path, "val"), out_size=(320, 180))
    train = ChallengeViews(DeepSportDataset(tmp_path, "train"), out_size=(320, 180), seed=4)
    assert val.fixed and not train.fixed and len(val) == len(train) == 2
    first = val[0]
    assert first.image.shape == (180, 320, 3) and not first.camera.has_distortion
    assert first.camera.image_size == (320, 180)
    val.set_epoch(7)
    np.testing.assert_array_equal(val[0].camera.K, first.camera.K)
    again = ChallengeViews(DeepSportDataset(tmp_path, "val"), out_size=(320, 180), seed=0)
    np.testing.assert_array_equal(again[0].image, first.image)
    a = train[1]
    np.testing.assert_array_equal(train[1].camera.K, a.camera.K)  # pure function of epoch
    train.set_epoch(1)
    assert not np.allclose(train[1].camera.K, a.camera.K)
    train.set_epoch(0)
    np.testing.assert_array_equal(train[1].camera.K, a.camera.K)


def test_view_modes_are_checked():
    camera = fixture_camera(0, 0)
    frame = Frame(np.zeros((410, 490, 3), np.uint8), camera, "k")
    with pytest.raises(InputError, match="distortion"):
        cut_challenge_view(frame, np.eye(3), (64, 36), distortion="fisheye")
    with pytest.raises(InputError, match="distortion"):
        ChallengeViews([frame], distortion="none")
