"""Flip, colour jitter and normalisation."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import fixture_camera

from kalicalib.court import FIBA, PAPER_GRID
from kalicalib.datasets.augment import (
    NO_AUGMENT,
    AugmentConfig,
    Augmenter,
    ColorJitter,
    flip_frame,
)
from kalicalib.datasets.targets import project_keypoints
from kalicalib.network.inputs import denormalize_rgb, normalize_rgb
from kalicalib.synthetic.blank import render_blank_court


def _mirrored_projections(camera, width):
    """The original projections mirrored in the image (u → W − 1 − u), labels permuted."""
    pts, visible = project_keypoints(camera, PAPER_GRID, camera.image_size)
    perm = PAPER_GRID.mirror_permutation
    mirrored = pts[perm].copy()
    mirrored[:, 0] = width - 1 - mirrored[:, 0]
    return mirrored, visible[perm]


@pytest.mark.parametrize("distorted", [False, True])
def test_flipped_camera_sees_the_mirrored_labels(distorted):
    for number in range(3):
        for c in range(2):
            camera = fixture_camera(number, c)
            if not distorted:
                camera = camera.without_distortion()
            w, h = camera.image_size
            image = np.zeros((h, w, 3), np.uint8)
            _, flipped = flip_frame(image, camera, FIBA)
            got, got_visible = project_keypoints(flipped, PAPER_GRID, (w, h))
            want, want_visible = _mirrored_projections(camera, w)
            assert np.array_equal(got_visible, want_visible) and got_visible.sum() >= 4
            assert np.abs(got[got_visible] - want[want_visible]).max() < 0.01


def test_flip_on_real_poses(real_cameras):
    for camera in real_cameras[::8]:
        _, flipped = flip_frame(np.zeros((540, 960, 3), np.uint8), camera)
        got, ok = project_keypoints(flipped, PAPER_GRID, (960, 540))
        want, want_ok = _mirrored_projections(camera, 960)
        assert np.array_equal(ok, want_ok)
        assert np.abs(got[ok] - want[ok]).max() < 0.01


def test_flip_mirrors_the_image():
    camera = fixture_camera(0, 0)
    image = render_blank_court(camera, camera.image_size)
    flipped, _ = flip_frame(image, camera)
    np.testing.assert_array_equal(flipped, image[:, ::-1])


def test_color_jitter_is_seeded_and_changes_colours():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    jitter = ColorJitter()
    a = jitter(image, np.random.default_rng(5))
    b = jitter(image, np.random.default_rng(5))
    c = jitter(image, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert a.shape == image.shape and a.dtype == np.uint8
    assert np.abs(a.astype(int) - c).mean() > 1.0
    assert np.abs(a.astype(int) - image).mean() > 1.0


def test_switches_turn_augmentations_off():
    camera = fixture_camera(1, 0)
    image = render_blank_court(camera, camera.image_size)
    clean = Augmenter(NO_AUGMENT)
    flips = 0
    for seed in range(40):
        rgb, cam, flipped = clean(image, camera, np.random.default_rng(seed))
        assert not flipped and cam is camera
        np.testing.assert_array_equal(rgb, image[..., ::-1])
        flips += Augmenter(AugmentConfig(color_jitter=False))(
            image, camera, np.random.default_rng(seed))[2]
    assert 8 <= flips <= 32  # p = 0.5 over 40 draws


def test_normalisation_round_trip():
    rgb = np.random.default_rng(1).integers(0, 256, (8, 12, 3), dtype=np.uint8)
    x = normalize_rgb(rgb)
    assert x.shape == (3, 8, 12) and x.dtype == np.float32
    ref = (rgb[..., 0] / 255.0 - 0.485) / 0.229
    np.testing.assert_allclose(x[0], ref, atol=1e-5)
    np.testing.assert_array_equal(denormalize_rgb(x), rgb)
    raw = normalize_rgb(rgb, imagenet=False)
    assert 0.0 <= raw.min() and raw.max() <= 1.0
