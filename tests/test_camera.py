import cv2
import numpy as np
import pytest
from helpers import SIZE, broadcast_cameras
from hypothesis import given, settings
from hypothesis import strategies as st

from kalicalib.camera import Camera, crop_scale_matrix
from kalicalib.court import FIBA, PAPER_GRID
from kalicalib.errors import DegenerateGeometryError, InputError
from kalicalib.homography import homography_to_camera


def test_real_cameras_reproduce_their_P(pose_files):
    import json

    for path in pose_files:
        views = json.loads(path.read_text())[1:]
        from kalicalib.challenge import read_ground_truth

        _, cameras = read_ground_truth(path)
        for view, cam in zip(views, cameras):
            P = np.array(view["P"]).reshape(3, 4)
            assert np.allclose(cam.P / cam.P[2, 3], P / P[2, 3], rtol=1e-5, atol=1e-7)
            assert np.allclose(cam.C, view["C"], atol=0.05)
            assert cam.C[2] < 0  # above the floor in this z-down world


@settings(max_examples=60, deadline=None)
@given(broadcast_cameras(centred=False), st.floats(-3.0, 3.0))
def test_from_projection_round_trip(camera, scale):
    if abs(scale) < 1e-3:
        scale = 1.0
    again = Camera.from_projection(scale * camera.P, SIZE)
    assert np.allclose(again.K, camera.K, rtol=1e-8, atol=1e-6)
    assert np.allclose(again.R, camera.R, atol=1e-9)
    assert np.allclose(again.T, camera.T, rtol=1e-8, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(broadcast_cameras(centred=False, distortion=True), st.floats(-400, 0))
def test_project_then_back_project_returns_the_points(camera, z):
    pts = PAPER_GRID.points_cm[:91].copy()
    pts[:, 2] = z
    px, valid = camera.world_to_image(pts)
    assert valid.sum() >= 4
    pts, px = pts[valid], px[valid]
    back, valid = camera.image_to_plane(px, z)
    assert valid.all()
    assert np.allclose(back, pts, atol=1e-3 * (1 + np.abs(pts).max() / 100))


def test_points_behind_the_camera_are_flagged():
    cam = Camera.look_at([1400, 3000, -1000], [1400, 750, 0], 1000, SIZE)
    px, in_front = cam.world_to_image([[1400, 750, 0], [1400, 4000, 0]])  # second is behind
    assert in_front.tolist() == [True, False]
    assert np.isfinite(px[0]).all() and np.isnan(px[1]).all()


def test_pixels_above_the_horizon_do_not_hit_the_floor():
    cam = Camera.look_at([1400, 3000, -1000], [1400, 750, 0], 1000, SIZE)
    # The horizon of a camera tilted ~23° down sits above the image; tilt the ray upward
    # by looking at a far pixel row way above the image.
    pts, valid = cam.image_to_floor([[480, 270], [480, -5000]])
    assert valid.tolist() == [True, False]
    assert np.isnan(pts[1]).all()


def test_camera_on_the_plane_is_degenerate():
    cam = Camera.look_at([1400, 3000, 0.0], [1400, 750, 300], 1000, SIZE)
    with pytest.raises(DegenerateGeometryError, match="plane"):
        cam.image_to_floor([[480, 270]])


def test_invalid_parameters_raise():
    good = Camera.look_at([1400, 3000, -1000], [1400, 750, 0], 1000, SIZE)
    with pytest.raises(InputError, match="rotation"):
        Camera(K=good.K, R=good.R * 1.1, T=good.T)
    with pytest.raises(InputError, match="focal"):
        Camera(K=np.diag([-1000.0, 1000, 1]), R=good.R, T=good.T)
    with pytest.raises(InputError, match=r"expected shape \(3, 3\)"):
        Camera(K=np.eye(2), R=good.R, T=good.T)
    with pytest.raises(InputError, match="NaN"):
        Camera(K=good.K, R=good.R, T=[np.nan, 0, 0])
    with pytest.raises(DegenerateGeometryError):
        Camera.look_at([0, 0, -100], [0, 0, 0], 1000, SIZE)  # straight down


@settings(max_examples=40, deadline=None)
@given(broadcast_cameras(centred=False, distortion=True), st.floats(-300, 300), st.floats(-300, 300),
       st.floats(0.2, 3.0))
def test_crop_and_scale_update_K(camera, x0, y0, scale):
    A = crop_scale_matrix(x0, y0, scale)
    moved = camera.transformed(A)
    px, ok = camera.world_to_image(PAPER_GRID.points_cm)
    expected = px @ A[:2, :2].T + A[:2, 2]
    got, ok_moved = moved.world_to_image(PAPER_GRID.points_cm)
    assert np.array_equal(ok, ok_moved) and ok.sum() >= 4
    assert np.abs(got[ok] - expected[ok]).max() < 1e-6
    cropped = camera.cropped(x0, y0).world_to_image(PAPER_GRID.points_cm)[0]
    assert np.abs(cropped[ok] - (px[ok] - [x0, y0])).max() < 1e-6


def test_scaled_matches_cv2_resize_pixel_centres():
    image = np.zeros((540, 960), np.float32)
    image[200:204, 300:304] = 1.0  # blob centred on pixel (301.5, 201.5)
    small = cv2.resize(image, (480, 270), interpolation=cv2.INTER_AREA)
    ys, xs = np.mgrid[:270, :480]
    centroid = np.array([(xs * small).sum(), (ys * small).sum()]) / small.sum()
    A = crop_scale_matrix(0, 0, 0.5)
    assert np.allclose(A[:2, :2] @ [301.5, 201.5] + A[:2, 2], centroid, atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(broadcast_cameras(centred=False, distortion=True))
def test_flipped_camera_sees_the_mirrored_court(camera):
    flipped = camera.flipped(FIBA.length_cm)
    pts = PAPER_GRID.points_cm
    mirrored = pts.copy()
    mirrored[:, 0] = FIBA.length_cm - mirrored[:, 0]
    px, ok = camera.world_to_image(pts)
    got, ok_flipped = flipped.world_to_image(mirrored)
    assert np.array_equal(ok, ok_flipped)
    assert np.abs(got[ok, 0] - (SIZE[0] - 1 - px[ok, 0])).max() < 1e-6
    assert np.abs(got[ok, 1] - px[ok, 1]).max() < 1e-6
    # labels permuted: the flipped camera's keypoint k is the original keypoint perm[k]
    got_labels, _ = flipped.world_to_image(pts)
    perm = PAPER_GRID.mirror_permutation
    okp = ok[perm]
    assert np.abs(got_labels[okp, 0] - (SIZE[0] - 1 - px[perm][okp, 0])).max() < 1e-6
    assert np.linalg.det(flipped.R) == pytest.approx(1.0)
    assert flipped.C[2] == pytest.approx(camera.C[2])


def test_flip_matches_cv2_flip():
    cam = Camera.look_at([1400, 3000, -1000], [700, 750, 0], 1000, SIZE)
    image = np.zeros((540, 960), np.uint8)
    (u, v), = cam.world_to_image([[580.0, 750.0, 0.0]])[0]
    cv2.circle(image, (int(round(u)), int(round(v))), 3, 255, -1)
    flipped_image = cv2.flip(image, 1)
    (fu, fv), = cam.flipped(FIBA.length_cm).world_to_image([[2800 - 580.0, 750.0, 0.0]])[0]
    ys, xs = np.nonzero(flipped_image)
    assert abs(xs.mean() - fu) < 0.6 and abs(ys.mean() - fv) < 0.6


def test_a_built_camera_is_the_checked_one_without_the_checks():
    cam = Camera.look_at([1400, 4500, -800], [1400, 750, 0], 1200, (960, 540))
    built = Camera.built(cam.K, cam.R, cam.T, (960.0, 540.0))
    assert built.image_size == (960, 540) and not built.has_distortion
    for name in ("K", "R", "T", "kc"):
        np.testing.assert_array_equal(getattr(built, name), getattr(cam, name))
    X = np.array([[0.0, 0, 0], [1400, 750, -305]])
    np.testing.assert_array_equal(built.world_to_image(X)[0], cam.world_to_image(X)[0])
    # the cameras the homography module builds this way pass every check of the constructor
    for centre, target, focal in (([1400, 4500, -800], [1400, 750, 0], 1200),
                                  ([300, 3000, -1500], [2000, 900, 0], 2500),
                                  ([2600, 2500, -600], [500, 300, 0], 900)):
        made = homography_to_camera(Camera.look_at(centre, target, focal, SIZE).floor_homography,
                                    SIZE)
        Camera(K=made.K, R=made.R, T=made.T, image_size=made.image_size)
