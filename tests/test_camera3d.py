"""The full 3-D camera: the camera family of a floor homography, focal length, principal
point from the backboards and rims, k1 from the painted lines, rays and the ball."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kalicalib.ball import ball_position
from kalicalib.camera import Camera
from kalicalib.challenge import read_ground_truth
from kalicalib.cli import main
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.errors import DegenerateGeometryError, InputError
from kalicalib.homography import PlanarCameras, focal_from_homography, homography_to_camera
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import RegistrationConfig, register_heatmaps
from kalicalib.registration.calibrate import (CameraConfig, Observations, estimate_camera,
                                              parse_principal_point, resolve_mode)
from kalicalib.registration.lens import LensConfig
from kalicalib.registration.refine import LineSearch
from kalicalib.synthetic import SyntheticRenderer
from kalicalib.synthetic.render import render_frame
from kalicalib.synthetic.scene import Ball, measure_ball
from kalicalib.synthetic.seeding import stream_rng

RENDERER = SyntheticRenderer(seed=7)
FULL = (1280, 720)
RIMS = PAPER_GRID.points_cm[PAPER_GRID.n_grid:]


@pytest.fixture(scope="module")
def val_cameras(dsr_val_path):
    return read_ground_truth(dsr_val_path)[1]


def full_frame(pose: Camera, hfov_deg: float = 40.0, k1: float = 0.0) -> Camera:
    w, h = FULL
    f = w / 2 / np.tan(np.deg2rad(hfov_deg) / 2)
    return Camera(K=[[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], R=pose.R, T=pose.T,
                  kc=[k1, 0, 0, 0, 0], image_size=FULL)


def oracle(camera: Camera, image, config=RegistrationConfig()):
    probs = frame_targets(camera, PAPER_GRID, camera.image_size)["target"]
    return register_heatmaps(probs, PAPER_GRID, camera.image_size, config, image_bgr=image)


# ------------------------------------------------------------------ the camera family
def test_every_member_of_the_family_is_exact_on_the_floor(val_cameras):
    for truth in val_cameras[:20:4]:
        family = PlanarCameras(truth.floor_homography, truth.image_size)
        ts = np.linspace(family.lo, family.hi, 9)[1:-1]
        for t, q, C in zip(ts, family.z_columns(ts), family.centres(ts)):
            cam = family.camera(t)
            H = cam.floor_homography
            assert np.allclose(H / H[2, 2], truth.floor_homography / truth.floor_homography[2, 2],
                               rtol=1e-6, atol=1e-9)
            assert np.allclose(cam.C, C, atol=1e-6)  # the vectorised centres agree
            X = np.array([[300.0, 750.0, -305.0]])
            h = np.append(X[0, :2], 1.0) @ family.H.T + X[0, 2] * q
            assert np.allclose(cam.world_to_image(X)[0][0], h[:2] / h[2], atol=1e-6)
        # one member is the true camera: the family holds the principal point's line
        grid = np.linspace(family.lo, family.hi, 4001)[1:-1]
        pps = np.array([family.principal_point(t) for t in grid])
        true_t = grid[np.argmin(np.linalg.norm(pps - truth.K[:2, 2], axis=1))]
        assert np.linalg.norm(family.principal_point(true_t) - truth.K[:2, 2]) < 2.0
        cam = homography_to_camera(truth.floor_homography, truth.image_size)
        assert np.allclose(cam.K, family.camera(family.nearest()).K)
        # the family keeps its last members' columns: other members are not answered from them
        family.z_columns(ts[:3])
        assert np.allclose(family.centres(ts[3:]), [family.camera(t).C for t in ts[3:]],
                           atol=1e-6)


def test_focal_from_a_homography_with_a_known_principal_point_is_exact(val_cameras):
    for pose in val_cameras[:30:6]:
        truth = full_frame(pose)
        f = focal_from_homography(truth.floor_homography, truth.K[:2, 2])
        assert abs(f / truth.K[0, 0] - 1) < 1e-6


def test_a_fronto_parallel_floor_has_no_focal_length():
    top_down = np.array([[2.0, 0, 100], [0, 2.0, 50], [0, 0, 1.0]])
    with pytest.raises(DegenerateGeometryError, match="fronto-parallel"):
        focal_from_homography(top_down, (480, 270))


# ------------------------------------------------------------------ principal point
def test_principal_point_modes_parse_and_resolve():
    assert parse_principal_point("centre") == "centre"
    assert parse_principal_point("12.5,-30") == (12.5, -30.0)
    with pytest.raises(InputError, match="--principal-point"):
        parse_principal_point("middle")
    assert resolve_mode("auto", (960, 540)) == "free"  # the challenge's crops
    assert np.allclose(resolve_mode("auto", (1920, 1080)), [959.5, 539.5])
    with pytest.raises(InputError, match="principal_point"):
        CameraConfig(principal_point="middle")


def _crop_case(val_cameras, index):
    truth = val_cameras[index]
    image = RENDERER.render_camera(truth, index).image
    H = truth.floor_homography / truth.floor_homography[2, 2]
    inl = np.flatnonzero(np.isfinite(frame_targets(truth, PAPER_GRID, truth.image_size)[
        "keypoints_px"][: PAPER_GRID.n_grid]).all(1))
    uv, _ = truth.court_to_image(PAPER_GRID.grid_points_cm[inl])
    ok = np.isfinite(uv).all(1)
    obs = Observations(PAPER_GRID.grid_points_cm[inl][ok], uv[ok])
    return truth, image, H, obs


@pytest.mark.parametrize("index", [81, 90, 110])
def test_the_backboards_place_an_off_centre_principal_point(val_cameras, index):
    truth, image, H, obs = _crop_case(val_cameras, index)
    assumed, _ = estimate_camera(H, truth.image_size, obs, CameraConfig("free", backboards=False))
    found, provenance = estimate_camera(H, truth.image_size, obs, CameraConfig("free"),
                                        LineSearch(image))
    before = np.linalg.norm(assumed.K[:2, 2] - truth.K[:2, 2])
    after = np.linalg.norm(found.K[:2, 2] - truth.K[:2, 2])
    assert before > 80  # the centre assumption is far off on these views
    assert after < before / 3, provenance["principal_point_px"]
    assert provenance["principal_point_px"]["source"].startswith("estimated: the backboard")
    assert np.allclose(found.floor_homography / found.floor_homography[2, 2], H, atol=1e-6)
    # the scan after a lens estimate looks only near the first one's point: the same point
    # from there, and not from a start far from it
    again, provenance_again = estimate_camera(H, truth.image_size, obs, CameraConfig("free"),
                                              LineSearch(image), scan_near_px=found.K[:2, 2])
    assert np.linalg.norm(again.K[:2, 2] - found.K[:2, 2]) < 1.0
    assert provenance_again["principal_point_px"]["source"] == \
        provenance["principal_point_px"]["source"]
    far = found.K[:2, 2] + 3 * (found.K[:2, 2] - assumed.K[:2, 2])
    wrong, _ = estimate_camera(H, truth.image_size, obs, CameraConfig("free"),
                               LineSearch(image), scan_near_px=far)
    assert np.linalg.norm(wrong.K[:2, 2] - truth.K[:2, 2]) > after


def test_exact_rim_keypoints_fix_the_principal_point_and_wrong_ones_are_refused(val_cameras):
    truth, _, H, obs = _crop_case(val_cameras, 81)
    rims_px, _ = truth.world_to_image(RIMS)
    visible = (rims_px[:, 0] > 0) & (rims_px[:, 0] < 960) & (rims_px[:, 1] > 0) & (
        rims_px[:, 1] < 540)
    assert visible.any()
    obs.rims_cm, obs.rims_px, obs.rim_scores = RIMS, rims_px, visible.astype(float)
    config = CameraConfig("free", rim_keypoints=True, backboards=False)
    cam, provenance = estimate_camera(H, truth.image_size, obs, config)
    assert np.linalg.norm(cam.K[:2, 2] - truth.K[:2, 2]) < 10.0
    assert provenance["principal_point_px"]["std"] is not None
    obs.rims_px = rims_px + np.where(visible[:, None], [0.0, -80.0], 0.0)  # a rim 80 px off
    cam, provenance = estimate_camera(H, truth.image_size, obs, config)
    assert "disagree" in provenance["principal_point_px"]["source"]


def test_a_full_frame_keeps_its_centred_principal_point_and_true_focal_length(val_cameras):
    truth = full_frame(val_cameras[3])
    image = RENDERER.render_camera(truth, 3).image
    reg = oracle(truth, image)
    assert reg.ok
    assert np.linalg.norm(reg.camera.K[:2, 2] - truth.K[:2, 2]) < 3.0
    assert abs(reg.camera.K[0, 0] / truth.K[0, 0] - 1) < 0.002
    assert np.linalg.norm(reg.camera.C - truth.C) < 5.0
    assert "image centre" in reg.camera_provenance["principal_point_px"]["source"]
    json.dumps(reg.to_dict())  # the provenance is JSON


# ------------------------------------------------------------------ lens
def test_k1_is_recovered_from_the_painted_lines_and_the_floor_improves(val_cameras):
    truth = full_frame(val_cameras[0], hfov_deg=46.0, k1=-0.1)
    image = RENDERER.render_camera(truth, 0).image
    with_lens = oracle(truth, image)
    without = oracle(truth, image, RegistrationConfig(lens=LensConfig(enabled=False)))
    k1 = with_lens.camera_provenance["k1"]
    assert k1["source"].startswith("estimated"), k1
    assert abs(with_lens.camera.kc[0] / -0.1 - 1) < 0.25
    error = [per_image_errors_cm(r.camera.P[None], truth.P[None], *FULL)[0]
             for r in (with_lens, without)]
    assert error[0] <= error[1]
    # the distortion is used consistently: a floor point's pixel maps back to it
    xy = np.array([[900.0, 400.0]])
    px = with_lens.court_to_image(xy)
    assert np.allclose(with_lens.image_to_court(px), xy, atol=1e-3)


def test_a_narrow_challenge_view_assumes_no_lens(val_cameras):
    truth = val_cameras[5]
    image = RENDERER.render_camera(truth, 5).image
    reg = oracle(truth, image)
    assert reg.camera.kc[0] == 0.0
    assert reg.camera_provenance["k1"]["source"].startswith("assumed: 0")


# ------------------------------------------------------------------ rays and the ball
def test_rays_and_planes_go_back_through_the_points(val_cameras):
    truth = full_frame(val_cameras[2], k1=-0.08)
    reg = oracle(truth, RENDERER.render_camera(truth, 2).image)
    X = np.array([[700.0, 600.0, -200.0], [1100.0, 900.0, -50.0]])
    px = reg.court_to_image(X)
    C, d = reg.ray(px)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    s = (X[:, 2] - C[2]) / d[:, 2]
    assert np.allclose(C + s[:, None] * d, X, atol=1e-3)
    assert np.allclose(reg.image_to_plane(px[:1], -200.0), X[:1], atol=1e-3)
    assert np.allclose(reg.image_to_plane(px[:1], -2.0, unit="m"), X[:1] / 100, atol=1e-5)


def test_a_sphere_seen_anywhere_is_placed_exactly():
    camera = Camera.look_at([1400, 3300, -1100], [900, 700, 0], 1500.0, FULL, roll_deg=2)
    for centre in ([600.0, 500.0, -250.0], [1500.0, 1200.0, -120.0]):
        centre = np.array(centre)
        # the silhouette's horizontal extent: rays tangent to the sphere in the image row
        C = camera.C
        to_ball = centre - C
        D = np.linalg.norm(to_ball)
        half = np.arcsin(12.0 / D)
        right = camera.R[0] - (camera.R[0] @ to_ball) / D ** 2 * to_ball
        right /= np.linalg.norm(right)
        ends = [C + np.cos(half) * to_ball + s * np.sin(half) * D * right for s in (-1, 1)]
        (u0, v0), (u1, v1) = camera.world_to_image(np.array(ends))[0]
        centre_px = camera.world_to_image(centre[None])[0][0]
        est = ball_position(camera, centre_px, np.hypot(u1 - u0, v1 - v0))
        assert np.linalg.norm(est - centre) < 0.02 * D


CRISP = RENDERER.appearance.__class__(players=False, motion_blur=False, noise=False, jpeg=False,
                                      score_bar=False)  # so the ball's outline is measurable


def test_a_rendered_ball_is_placed_within_ten_percent_of_its_height(val_cameras):
    errors = []
    for index, pixel, height in ((1, [640, 420], 250.0), (4, [500, 500], 120.0),
                                 (6, [800, 380], 380.0)):
        truth = full_frame(val_cameras[index]).scaled(2.0)  # 2560×1440: a 50 px ball
        centre = truth.image_to_plane(2 * np.array([pixel], float), -height)[0][0]
        assert 800 < np.linalg.norm(centre - truth.C) < 2000  # 8–20 m away
        arena = RENDERER.arena(RENDERER.arena_key(index // 2))
        images = [render_frame(truth, arena, items, stream_rng(3, "ball", index), CRISP).image
                  for items in ([Ball(centre, colour_bgr=(255, 255, 255))],
                                [Ball(centre, colour_bgr=(0, 0, 0))])]
        est = ball_position(truth, *measure_ball(*images))
        errors.append(abs(est[2] / centre[2] - 1))
    assert max(errors) < 0.10, errors


def test_bad_ball_sizes_are_one_line_errors():
    camera = Camera.look_at([1400, 3300, -1100], [900, 700, 0], 1500.0, FULL)
    with pytest.raises(InputError, match="diameter_px"):
        ball_position(camera, [640, 360], 0.0)
    with pytest.raises(InputError, match="diameter_cm"):
        ball_position(camera, [640, 360], 20.0, diameter_cm=-1)


# ------------------------------------------------------------------ command line
def test_predict_rejects_a_bad_principal_point_on_one_line(tmp_path, capsys):
    assert main(["predict", "x.png", "--out", str(tmp_path), "--principal-point", "0,nan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--principal-point" in err[0]


def test_a_given_principal_point_is_held_and_said_so(val_cameras):
    truth = full_frame(val_cameras[3])
    image = RENDERER.render_camera(truth, 3).image
    given = (truth.K[0, 2] + 0.4, truth.K[1, 2] - 0.3)
    reg = oracle(truth, image, RegistrationConfig(camera=CameraConfig(principal_point=given)))
    source = reg.camera_provenance["principal_point_px"]["source"]
    assert source.startswith("given by the user"), source
    assert np.linalg.norm(reg.camera.K[:2, 2] - np.array(given)) < 3.0
    assert per_image_errors_cm(reg.camera.P[None], truth.P[None], *FULL)[0] < 2.0
