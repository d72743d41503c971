"""Keypoint projections and disk heatmap targets, on synthetic points and the real poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import (
    OFFICIAL_CODE_RADIUS_HM,
    TargetConfig,
    disk_centre_of_mass_px,
    draw_targets,
    frame_targets,
    heatmap_targets,
    project_keypoints,
)
from kalicalib.errors import InputError
from kalicalib.heatmaps import image_to_heatmap_px
from kalicalib.metric import per_image_errors_cm

SIZE = (960, 540)


def _targets(points, visible, size=(160, 120), radius=2.5):
    return draw_targets(np.asarray(points, float), np.asarray(visible, bool), size,
                        len(points) + 1, radius)


def test_disk_is_the_subpixel_disk_of_the_exact_position():
    rng = np.random.default_rng(0)
    points = rng.uniform(30, 90, (3, 2)) + [[0, 0], [120, 0], [0, 60]]
    for radius in (2.5, 3.7, OFFICIAL_CODE_RADIUS_HM):
        target, complete = _targets(points[:, ::1], [True] * 3, (240, 180), radius)
        assert target.shape == (4, 45, 60) and target.dtype == np.float32
        rows, cols = np.mgrid[:45, :60]
        for k, p in enumerate(points):
            x, y = image_to_heatmap_px(p[None])[0]
            inside = (cols - x) ** 2 + (rows - y) ** 2 <= radius ** 2
            np.testing.assert_array_equal(target[k] == 1, inside)
        assert complete.all()
        np.testing.assert_array_equal(target[-1], 1 - target[:-1].sum(axis=0))
        assert set(np.unique(target)) == {0.0, 1.0}


def test_centre_of_mass_of_complete_disks_is_near_the_keypoint():
    rng = np.random.default_rng(1)
    errors = []
    for p in rng.uniform([20, 20], [140, 100], (300, 2)):
        target, complete = _targets([p], [True])
        assert complete[0]
        errors.append(np.linalg.norm(disk_centre_of_mass_px(target)[0] - p))
    errors = np.array(errors)
    # a binary disk quantises: the bias is a fraction of a cell (4 px), zero on average
    assert errors.max() < 1.25 and errors.mean() < 0.7


def test_cut_and_overlapping_disks_are_flagged():
    points = [[2.0, 60.0], [80.0, 60.0], [84.0, 60.0], [40.0, 40.0]]
    target, complete = _targets(points, [True, True, True, False])
    assert complete.tolist() == [False, False, False, False]
    assert target[0].sum() > 0  # cut by the border, still drawn
    assert target[3].sum() == 0  # invisible: no disk
    # overlap: the nearer keypoint wins each cell, so cells stay one-hot
    assert target[:-1].sum(axis=0).max() == 1.0
    owner_1 = np.argwhere(target[1] == 1)[:, 1]
    owner_2 = np.argwhere(target[2] == 1)[:, 1]
    assert owner_1.max() < owner_2.min()


def test_checks_its_inputs():
    with pytest.raises(InputError, match="n_channels"):
        draw_targets(np.zeros((3, 2)), np.ones(3, bool), (64, 64), 3)
    with pytest.raises(InputError, match="finite"):
        draw_targets(np.full((1, 2), np.nan), [True], (64, 64), 2)
    with pytest.raises(InputError, match="multiple of the heatmap stride"):
        heatmap_targets(np.zeros((1, 2)), [False], (65, 64), 2)
    with pytest.raises(InputError, match="radius_hm"):
        TargetConfig(radius_hm=0)


def test_behind_and_outside_give_no_disk():
    camera = Camera.look_at([1400, 3000, -1000], [1400, 750, 0], 500.0, (320, 180))
    points, visible = project_keypoints(camera, PAPER_GRID, (320, 180))
    assert points.shape == (93, 2) and visible.shape == (93,)
    away = Camera.look_at([1400, 3000, -1000], [1400, 6000, 0], 500.0, (320, 180))
    behind_points, behind = project_keypoints(away, PAPER_GRID, (320, 180))
    assert not behind.any() and np.isnan(behind_points).any()
    out = frame_targets(away, PAPER_GRID, (320, 180))
    assert out["target"][:-1].sum() == 0 and (out["target"][-1] == 1).all()
    inside = (points[:, 0] >= -0.5) & (points[:, 0] < 319.5) & (points[:, 1] >= -0.5) & (
        points[:, 1] < 179.5)
    np.testing.assert_array_equal(visible, inside)


def test_projections_and_targets_on_real_poses(real_cameras):
    n_visible, rims = [], []
    for camera in real_cameras:
        out = frame_targets(camera, PAPER_GRID, SIZE)
        target, visible = out["target"], out["visible"]
        n_visible.append(int(visible[:PAPER_GRID.n_grid].sum()))
        rims.append(int(visible[list(PAPER_GRID.rim_indices)].sum()))
        drawn = target[:-1].sum(axis=(1, 2)) > 0
        np.testing.assert_array_equal(drawn, visible)  # rims included
        assert np.allclose(target.sum(axis=0), 1.0)
    # the shared README's statistics of the real views: median 21 of 91, min 3; rims never both
    assert 15 <= np.median(n_visible) <= 28 and min(n_visible) >= 3
    assert max(rims) == 1 and 0.1 < np.mean(rims) < 0.5


def test_oracle_decode_of_targets_is_within_two_cm(real_cameras):
    """Centres of mass of complete disks → homography → official metric."""
    pred, gt = [], []
    n = PAPER_GRID.n_grid
    cameras = real_cameras[::2]
    for camera in cameras:
        out = frame_targets(camera, PAPER_GRID, SIZE)
        use = out["disk_complete"][:n]
        if use.sum() < 4:
            continue
        com = disk_centre_of_mass_px(out["target"])[:n]
        H, _ = cv2.findHomography(PAPER_GRID.grid_points_cm[use], com[use], 0)
        P = camera.P.copy()
        P[:, [0, 1, 3]] = H / H[2, 2] * camera.floor_homography[2, 2]
        pred.append(P)
        gt.append(camera.P)
    assert len(pred) > 0.9 * len(cameras)
    errors = per_image_errors_cm(np.array(pred), np.array(gt), *SIZE)
    assert errors.mean() < 2.0
