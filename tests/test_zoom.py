"""Zoomed views of labelled frames: exact cameras, windows inside the image, seeded."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from helpers import ListFrames
from kalicalib.camera import Camera
from kalicalib.court import FIBA
from kalicalib.datasets.base import Frame
from kalicalib.datasets.zoom import ZoomConfig, ZoomedViews, sample_zoom_matrix
from kalicalib.errors import KalicalibError

SIZE = (960, 540)
KC = np.array([-0.09, 0.015, 0.0, 0.0, 0.0])


def _camera() -> Camera:
    cam = Camera.look_at([1400, 3300, -1100], [1000, 700, 0], focal_px=900.0, image_size=SIZE)
    return Camera(cam.K, cam.R, cam.T, KC, SIZE)


def _texture(seed: int = 0) -> np.ndarray:
    """A smooth random image in 20..235 (no zero pixel: an empty border would show)."""
    noise = np.random.default_rng(seed).uniform(0, 255, (SIZE[1], SIZE[0], 3)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 6)
    smooth = (smooth - smooth.min()) / (np.ptp(smooth) + 1e-6)
    return (20 + 215 * smooth).astype(np.uint8)


def _sample(image: np.ndarray, px: np.ndarray) -> np.ndarray:
    m = px.astype(np.float32).reshape(-1, 1, 2)
    return cv2.remap(image, m[..., 0], m[..., 1], cv2.INTER_LINEAR).reshape(-1, 3).astype(float)


def test_a_zoomed_view_shows_each_court_point_where_its_camera_projects_it():
    frame = Frame(_texture(), _camera(), "f")
    source = ZoomedViews(ListFrames([frame]), ZoomConfig(share=1.0, zoom_range=(2.0, 2.0)), seed=3)
    view = source[0]
    assert view.camera.K[0, 0] == pytest.approx(2 * frame.camera.K[0, 0])
    np.testing.assert_allclose(view.camera.kc, KC)
    pts = np.random.default_rng(1).uniform([0, 0], [FIBA.length_cm, FIBA.width_cm], (4000, 2))
    a, ok_a = frame.camera.court_to_image(pts)
    b, ok_b = view.camera.court_to_image(pts)
    inside = ok_a & ok_b & (b[:, 0] > 2) & (b[:, 0] < SIZE[0] - 3) & (b[:, 1] > 2) & \
        (b[:, 1] < SIZE[1] - 3)
    assert inside.sum() > 100
    diff = np.abs(_sample(frame.image, a[inside]) - _sample(view.image, b[inside]))
    assert diff.mean() < 1.5  # the same texture at the same court point
    # a camera one pixel off in the frame would not match
    wrong = _sample(frame.image, a[inside] + [4.0, 0.0])
    assert np.abs(wrong - _sample(view.image, b[inside])).mean() > 3 * diff.mean()


def test_views_stay_inside_the_image_within_the_zoom_range_and_are_seeded():
    frame = Frame(_texture(1), _camera(), "f")
    config = ZoomConfig(share=1.0, zoom_range=(1.0, 2.5))
    source = ZoomedViews(ListFrames([frame] * 12), config, seed=7)
    zooms = []
    for i in range(12):
        view = source[i]
        assert view.image.shape == frame.image.shape
        assert view.image.min() > 0, "an empty border: the window left the image"
        zooms.append(view.camera.K[0, 0] / frame.camera.K[0, 0])
        assert view.key.startswith("f@zoom")
    assert min(zooms) >= 1.0 and max(zooms) <= 2.5 and np.ptp(zooms) > 0.3
    np.testing.assert_array_equal(source[5].image, ZoomedViews(
        ListFrames([frame] * 12), config, seed=7)[5].image)
    source.set_epoch(1)
    assert source.source.epochs == [1]
    assert not np.array_equal(source[5].camera.K, ZoomedViews(
        ListFrames([frame] * 12), config, seed=7)[5].camera.K)


def test_share_zero_passes_frames_and_a_courtless_frame_is_left_whole():
    frame = Frame(_texture(2), _camera(), "f")
    assert ZoomedViews(ListFrames([frame]), ZoomConfig(share=0.0))[0] is frame
    away = Camera.look_at([1400, 3300, -1100], [1400, 9000, -3000], focal_px=900.0,
                          image_size=SIZE)  # looks away from the court, over the stands
    assert sample_zoom_matrix(away, FIBA, np.random.default_rng(0), (1.5, 2.0)) is None
    lone = Frame(_texture(3), away, "g")
    assert ZoomedViews(ListFrames([lone]), ZoomConfig(share=1.0))[0] is lone
    shares = [ZoomedViews(ListFrames([frame] * 200), ZoomConfig(share=0.5))[i] is frame
              for i in range(200)]
    assert 70 < sum(shares) < 130


@pytest.mark.parametrize("kwargs", [dict(share=1.5), dict(zoom_range=(0.5, 2.0)),
                                    dict(zoom_range=(2.0, 1.5))])
def test_bad_zoom_configs_are_errors(kwargs):
    with pytest.raises(KalicalibError, match="ZoomConfig"):
        ZoomConfig(**kwargs)
