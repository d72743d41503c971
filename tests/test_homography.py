import numpy as np
import pytest
from helpers import SIZE, broadcast_cameras
from hypothesis import given, settings
from hypothesis import strategies as st

from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.errors import DegenerateGeometryError, InputError
from kalicalib.homography import (
    apply_homography,
    camera_from_correspondences,
    estimate_homography,
    homography_to_camera,
)
from kalicalib.metric import per_image_errors_cm


def _normalized(H):
    return H / np.linalg.norm(H) * np.sign(H[2, 2])


def _assert_valid_camera(cam):
    assert np.allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(cam.R) == pytest.approx(1.0)
    assert cam.C[2] < 0 and cam.K[0, 0] > 0


def test_every_real_pose_gives_a_metric_exact_valid_camera(real_cameras):
    assert len(real_cameras) == 260
    cams = [homography_to_camera(c.floor_homography, SIZE) for c in real_cameras]
    for cam in cams:
        _assert_valid_camera(cam)
    errors = per_image_errors_cm(np.stack([c.P for c in cams]),
                                 np.stack([c.P for c in real_cameras]))
    assert errors.max() < 0.5
    for cam, truth in zip(cams, real_cameras):
        assert np.allclose(_normalized(cam.floor_homography), _normalized(truth.floor_homography),
                           atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(broadcast_cameras(centred=True))
def test_centred_principal_point_recovers_the_focal_length(camera):
    cam = homography_to_camera(camera.floor_homography, SIZE)
    assert cam.K[0, 0] == pytest.approx(camera.K[0, 0], rel=0.01)
    assert np.allclose(cam.C, camera.C, atol=0.01 * np.linalg.norm(camera.C))
    _assert_valid_camera(cam)


@settings(max_examples=80, deadline=None)
@given(broadcast_cameras(centred=False), st.floats(-5, 5).filter(lambda s: abs(s) > 1e-3))
def test_homography_camera_round_trip(camera, scale):
    H = scale * camera.floor_homography
    cam = homography_to_camera(H, SIZE)
    _assert_valid_camera(cam)
    assert np.allclose(_normalized(cam.floor_homography), _normalized(H), atol=1e-9)
    again = homography_to_camera(cam.floor_homography, SIZE)
    assert np.allclose(again.P / again.P[2, 3], cam.P / cam.P[2, 3], rtol=1e-6, atol=1e-9)


def _visible_grid(camera):
    px, ok = camera.court_to_image(PAPER_GRID.grid_points_cm)
    ok &= (px[:, 0] >= 0) & (px[:, 0] < SIZE[0]) & (px[:, 1] >= 0) & (px[:, 1] < SIZE[1])
    return PAPER_GRID.grid_points_cm[ok], px[ok]


def test_ransac_rejects_outliers():
    camera = Camera.look_at([1400, 3000, -1000], [700, 750, 0], 1200, SIZE)
    court, px = _visible_grid(camera)
    rng = np.random.default_rng(0)
    noisy = px + rng.normal(0, 1.0, px.shape)
    bad = rng.choice(len(px), size=len(px) // 3, replace=False)
    noisy[bad] += rng.uniform(80, 300, (len(bad), 2)) * rng.choice([-1, 1], (len(bad), 2))
    H, inliers = estimate_homography(court, noisy)
    assert not inliers[bad].any() and inliers.sum() == len(px) - len(bad)
    cam = homography_to_camera(H, SIZE, visible_px=noisy[inliers])
    err = per_image_errors_cm(cam.P[None], camera.P[None])[0]
    assert err < 5.0
    # deterministic for a given seed
    assert np.array_equal(estimate_homography(court, noisy)[0], H)


def test_correspondences_to_camera():
    camera = Camera.look_at([1450, 2800, -900], [2100, 700, 0], 1500, SIZE, roll_deg=2)
    court, px = _visible_grid(camera)
    cam, H, inliers = camera_from_correspondences(court, px, SIZE)
    assert inliers.all()
    assert np.allclose(apply_homography(H, court), px, atol=1e-6)
    assert cam.K[0, 0] == pytest.approx(1500, rel=1e-3)


def test_degenerate_point_sets_raise():
    line = np.column_stack([np.arange(6) * 100.0, np.arange(6) * 50.0])
    with pytest.raises(DegenerateGeometryError, match="at least 4"):
        estimate_homography(line[:3], line[:3])
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        estimate_homography(line, line * 2 + 5)
    with pytest.raises(InputError, match="shape"):
        estimate_homography(np.zeros((5, 3)), np.zeros((5, 2)))
    with pytest.raises(InputError, match="shape"):
        estimate_homography(np.zeros((5, 2)), np.zeros((4, 2)))
    with pytest.raises(InputError, match="NaN"):
        estimate_homography(np.full((5, 2), np.nan), np.zeros((5, 2)))


def test_degenerate_homographies_raise():
    with pytest.raises(DegenerateGeometryError, match="singular"):
        homography_to_camera(np.ones((3, 3)), SIZE)
    # an affine map is a camera at infinity / fronto-parallel view: no finite focal length
    with pytest.raises(DegenerateGeometryError):
        homography_to_camera(np.array([[0.5, 0, 10], [0, 0.5, 20], [0, 0, 1.0]]), SIZE)
    # mirror image of a real view: the implied camera would be under the floor
    cam = Camera.look_at([1400, 3000, -1000], [700, 750, 0], 1200, SIZE)
    for mirror in ([[1, 0, 0], [0, -1, 539], [0, 0, 1]], [[-1, 0, 959], [0, 1, 0], [0, 0, 1]]):
        with pytest.raises(DegenerateGeometryError, match="not above the floor"):
            homography_to_camera(np.array(mirror, float) @ cam.floor_homography, SIZE)


def test_no_nan_escapes_for_random_homographies():
    rng = np.random.default_rng(1)
    for _ in range(300):
        H = rng.normal(size=(3, 3))
        try:
            cam = homography_to_camera(H, SIZE)
        except DegenerateGeometryError:
            continue
        assert np.all(np.isfinite(cam.P))
        assert np.allclose(_normalized(cam.floor_homography), _normalized(H), atol=1e-8)
