"""Heatmaps → keypoints → homography → camera (kalicalib.registration)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.challenge import read_ground_truth
from kalicalib.court import FEET_CM, PAPER_GRID
from kalicalib.datasets.targets import (
    OFFICIAL_CODE_RADIUS_HM,
    TargetConfig,
    draw_targets,
    frame_targets,
    project_keypoints,
)
from kalicalib.errors import InputError
from kalicalib.metric import per_image_errors_cm
from kalicalib.homography import apply_homography
from kalicalib.network.meta import bundled_weights_path
from kalicalib.registration import (
    MEAN_P_960x540,
    Registrar,
    RegistrationConfig,
    mean_camera,
    register_heatmaps,
)
from kalicalib.registration.fit import check_homography

SIZE = (960, 540)
GRID = PAPER_GRID


@pytest.fixture(scope="module")
def val_cameras(dsr_val_path):
    return read_ground_truth(dsr_val_path)[1]


def _broadcast_camera(size=SIZE) -> Camera:
    return Camera.look_at([1400, 3000, -1000], [900, 750, 0], focal_px=1.1 * size[0],
                          image_size=size, roll_deg=2.0)


def _errors(registrations, cameras, size=SIZE) -> np.ndarray:
    return per_image_errors_cm(np.array([r.camera.P for r in registrations]),
                               np.array([c.P for c in cameras]), *size)


def _n_visible_grid(camera, size=SIZE) -> int:
    return int(project_keypoints(camera, GRID, size)[1][: GRID.n_grid].sum())


@pytest.mark.parametrize("decoder", ["argmax", "channel"])
def test_oracle_heatmaps_of_real_poses_register_under_2_cm(val_cameras, decoder):
    """Measured (2.5-cell disks): 0.73 cm mean over the 163 views with ≥ 4 visible grid
    points, either decoder; the one view with 3 falls back."""
    config = RegistrationConfig(decoder=decoder)
    regs = [register_heatmaps(frame_targets(c, GRID, SIZE)["target"], GRID, SIZE, config)
            for c in val_cameras]
    errors = _errors(regs, val_cameras)
    enough = np.array([_n_visible_grid(c) >= 4 for c in val_cameras])
    assert enough.sum() > 150
    assert all(r.status == "ok" for r, e in zip(regs, enough) if e)
    assert errors[enough].mean() < 2.0
    for r in (r for r, e in zip(regs, enough) if not e):
        assert r.status == "fallback" and "at least 4 needed" in r.reason
        np.testing.assert_allclose(r.camera.P / r.camera.P[2, 3],
                                   MEAN_P_960x540 / MEAN_P_960x540[2, 3], rtol=1e-6, atol=1e-9)


def test_dropping_border_cut_disks_is_what_keeps_the_oracle_exact(val_cameras):
    """Measured with the official 5-cell disks over all 164 views: median 0.29 cm with the
    border-cut disks dropped, 0.82 cm with them kept (means 0.60 and 1.63 cm below 1 m)."""
    cams = val_cameras[::4]
    config = TargetConfig(radius_hm=OFFICIAL_CODE_RADIUS_HM)
    targets = [frame_targets(c, GRID, SIZE, config)["target"] for c in cams]
    kept = _errors([register_heatmaps(t, GRID, SIZE, RegistrationConfig(
        drop_border_keypoints=False)) for t in targets], cams)
    dropped = _errors([register_heatmaps(t, GRID, SIZE) for t in targets], cams)
    assert np.median(dropped) < 0.5 * np.median(kept)


def test_30_percent_random_outliers_still_register_under_5_cm(val_cameras):
    """30 % of the visible grid keypoints of each view moved to random pixels.

    Scored over the 162 views with ≥ 10 visible grid points, so that ≥ 7 true ones remain
    (with fewer, the survivors can be degenerate, e.g. 4 of 5 on one row). Measured with the
    default single RANSAC pass: 2.1 cm mean there; with an 8 px second pass 1.2 cm (checked
    below); over all 163 views with ≥ 4 points 5.8 cm, one of them (7 points) falling back.
    """
    rng = np.random.default_rng(0)
    regs, cams = [], []
    for camera in val_cameras:
        points, visible = project_keypoints(camera, GRID, SIZE)
        idx = np.flatnonzero(visible[: GRID.n_grid])
        if len(idx) < 4:
            continue
        points = points.copy()
        for k in rng.choice(idx, int(round(0.3 * len(idx))), replace=False):
            points[k] = rng.uniform([0, 0], [SIZE[0] - 1, SIZE[1] - 1])
        if len(idx) < 10:
            continue
        target, _ = draw_targets(points, visible, SIZE, GRID.n_channels)
        regs.append(register_heatmaps(target, GRID, SIZE))
        cams.append(camera)
    assert len(regs) > 150
    errors = _errors(regs, cams)
    assert errors.mean() < 5.0
    assert all(r.ok for r in regs)
    # the moved points are found: the inlier fraction is near the 70 % of true points
    assert 0.6 < np.mean([r.inliers.sum() / r.used.sum() for r in regs]) < 0.8
    refined = [register_heatmaps(draw_targets(r.keypoints_px, r.used, SIZE, GRID.n_channels)[0],
                                 GRID, SIZE, RegistrationConfig(refine_threshold_px=8.0))
               for r in regs[:40]]
    assert _errors(refined, cams[:40]).mean() < errors[:40].mean()


def _empty_heatmaps(size=SIZE) -> np.ndarray:
    probs = np.zeros((GRID.n_channels, size[1] // 4, size[0] // 4), np.float32)
    probs[-1] = 1.0
    return probs


def test_empty_heatmaps_fall_back_to_the_mean_camera_with_a_reason():
    reg = register_heatmaps(_empty_heatmaps(), GRID, SIZE)
    assert reg.status == "fallback" and not reg.ok
    assert reg.reason == "0 grid keypoints detected, at least 4 needed"
    assert reg.confidence == 0.0 and not reg.inliers.any()
    np.testing.assert_allclose(reg.camera.P / reg.camera.P[2, 3],
                               MEAN_P_960x540 / MEAN_P_960x540[2, 3], atol=1e-9)
    json.dumps(reg.to_dict())  # NaNs become null: valid JSON


def test_uniform_heatmaps_are_not_detections():
    probs = np.full((GRID.n_channels, 135, 240), 1 / GRID.n_channels, np.float32)
    reg = register_heatmaps(probs, GRID, SIZE)
    assert reg.status == "fallback" and "detected" in reg.reason


def test_collinear_keypoints_fall_back():
    camera = _broadcast_camera()
    points, visible = project_keypoints(camera, GRID, SIZE)
    one_row = np.zeros_like(visible)
    one_row[3 * GRID.cols: 4 * GRID.cols] = visible[3 * GRID.cols: 4 * GRID.cols]
    assert one_row.sum() >= 4
    target, _ = draw_targets(points, one_row, SIZE, GRID.n_channels)
    reg = register_heatmaps(target, GRID, SIZE)
    assert reg.status == "fallback" and "collinear" in reg.reason


def test_implausible_homography_falls_back():
    """A 5× shorter focal length: (W/4, H/2)–(3W/4, H/2) spans ~67 m of floor."""
    camera = _broadcast_camera()
    far = Camera(K=camera.K @ np.diag([0.2, 0.2, 1.0]) + np.array(
        [[0, 0, 0.8 * camera.K[0, 2]], [0, 0, 0.8 * camera.K[1, 2]], [0, 0, 0]]),
        R=camera.R, T=camera.T, image_size=SIZE)
    target = frame_targets(far, GRID, SIZE)["target"]
    reg = register_heatmaps(target, GRID, SIZE)
    assert reg.status == "fallback" and reg.reason.startswith("implausible homography")
    assert reg.distance_cm > 1800
    relaxed = register_heatmaps(target, GRID, SIZE, RegistrationConfig(max_distance_cm=1e6))
    assert relaxed.status == "ok"


def test_camera_on_the_far_side_falls_back():
    """Keypoints labelled as if the court were turned 180° (a symmetric court's classic
    confusion) fit a homography whose camera sits behind the far sideline."""
    camera = _broadcast_camera()
    L, W = GRID.court.length_cm, GRID.court.width_cm
    turn = np.array([[-1, 0, 0, L], [0, -1, 0, W], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    turned = Camera.from_projection(camera.P @ turn, SIZE)
    assert turned.C[1] < 0
    target = frame_targets(turned, GRID, SIZE)["target"]
    reg = register_heatmaps(target, GRID, SIZE)
    assert reg.status == "fallback" and reg.reason.startswith("implausible camera")
    free = register_heatmaps(target, GRID, SIZE, RegistrationConfig(camera_box_cm=None))
    assert free.status == "ok" and free.camera.C[1] < 0
    with pytest.raises(InputError, match="camera_box_cm"):
        RegistrationConfig(camera_box_cm=((0, 1), (0, 1)))


def test_a_camera_with_an_absurd_field_of_view_is_implausible():
    """A wrong fit seen on the hold-out set implied f = 24 px at 960 wide (174°): no
    broadcast camera. A 100° one still passes."""
    config = RegistrationConfig(max_distance_cm=1e6)  # this check alone
    reasons = {}
    for fov in (150.0, 100.0):
        f = SIZE[0] / 2 / np.tan(np.radians(fov / 2))
        H = Camera.look_at([1400, 3000, -1000], [1400, 750, 0], f, SIZE).P[:, [0, 1, 3]]
        visible = apply_homography(H, np.array([[1400.0, 750.0]]))
        reasons[fov], _, _, _ = check_homography(H, SIZE, config, visible)
        wider = RegistrationConfig(max_distance_cm=1e6, max_horizontal_fov_deg=175.0)
        assert check_homography(H, SIZE, wider, visible)[0] == ""
    assert reasons[100.0] == ""
    assert reasons[150.0].startswith("implausible camera: focal length 129 px, a 150°")
    with pytest.raises(InputError, match="max_horizontal_fov_deg"):
        RegistrationConfig(max_horizontal_fov_deg=180.0)


def test_custom_fallback_camera_is_used_at_the_image_size():
    fallback = _broadcast_camera()
    reg = register_heatmaps(_empty_heatmaps((480, 272)), GRID, (480, 270),
                            fallback_camera=fallback)
    assert reg.camera.image_size == (480, 270)
    expected = fallback.scaled(0.5, (480, 270))
    np.testing.assert_allclose(reg.camera.K[0, 0], expected.K[0, 0], rtol=1e-9)
    np.testing.assert_allclose(reg.camera.K[1, 1], expected.K[1, 1], rtol=1e-9)


def test_registration_api_image_court_round_trip_in_units():
    camera = _broadcast_camera()
    reg = register_heatmaps(frame_targets(camera, GRID, SIZE)["target"], GRID, SIZE)
    assert reg.ok and 0.5 < reg.confidence <= 1 and reg.reprojection_error_px < 2
    feet_cm = np.array([[600.0, 400.0], [1400.0, 750.0], [300.0, 1200.0]])
    px = reg.court_to_image(feet_cm)
    true_px, _ = camera.court_to_image(feet_cm)
    assert np.abs(px - true_px).max() < 2.0
    np.testing.assert_allclose(reg.image_to_court(px), feet_cm, atol=1e-6)
    np.testing.assert_allclose(reg.image_to_court(px, unit="m"), feet_cm / 100, atol=1e-8)
    np.testing.assert_allclose(reg.image_to_court(px, unit="ft"), feet_cm / FEET_CM, atol=1e-7)
    np.testing.assert_allclose(reg.court_to_image(feet_cm / 100, unit="m"), px, atol=1e-6)
    ball = reg.court_to_image([[14.0, 7.5, -3.05]], unit="m")
    assert np.isfinite(ball).all() and ball[0, 1] < reg.court_to_image([[14.0, 7.5]], "m")[0, 1]
    above_horizon = reg.image_to_court([[480.0, -2000.0]])
    assert np.isnan(above_horizon).all()
    with pytest.raises(InputError, match="unit"):
        reg.image_to_court(px, unit="yd")
    with pytest.raises(InputError, match="points"):
        reg.court_to_image(np.zeros((2, 4)))
    # both homographies agree with the camera
    H = reg.homography_court_to_image
    product = H @ reg.homography_image_to_court
    np.testing.assert_allclose(product / product[2, 2], np.eye(3), atol=1e-9)
    floor = reg.camera.floor_homography
    np.testing.assert_allclose(floor / floor[2, 2], H, rtol=1e-6, atol=1e-9)
    d = reg.to_dict()
    assert d["status"] == "ok" and len(d["camera"]["P"]) == 12
    assert d["n_inliers"] == reg.inliers.sum() and json.loads(json.dumps(d)) == d


def test_register_heatmaps_rejects_wrong_channel_counts():
    with pytest.raises(InputError, match="channels"):
        register_heatmaps(np.zeros((10, 8, 8), np.float32), GRID, SIZE)
    with pytest.raises(InputError, match="image_size"):
        register_heatmaps(_empty_heatmaps(), GRID, (0, 540))


def test_mean_camera_is_the_challenge_baseline_camera():
    P = mean_camera().P
    np.testing.assert_allclose(P / P[2, 3], MEAN_P_960x540 / MEAN_P_960x540[2, 3], atol=1e-9)
    assert mean_camera((1920, 1080)).image_size == (1920, 1080)


class _OracleNetwork:
    """Stand-in network: logits whose softmax is the disk targets of a known camera."""

    def __init__(self, camera_of_input):
        self.camera = camera_of_input
        self.calls = []

    def __call__(self, batch):
        self.calls.append(batch.shape)
        w, h = batch.shape[3], batch.shape[2]
        target = frame_targets(self.camera, GRID, (w, h))["target"]
        return np.repeat(20.0 * target[None], len(batch), axis=0)


def test_registrar_maps_keypoints_back_to_the_original_image_size():
    """The network sees a 480×272 resize of a 960×540 image (non-uniform scale)."""
    original = _broadcast_camera()
    sx, sy = 480 / 960, 272 / 540
    A = np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1.0]])
    net = _OracleNetwork(original.transformed(A, (480, 272)))
    # a blank image gives no line evidence, so the frames are unsure: no second opinion,
    # since this oracle answers the mirrored image with the same heatmaps
    registrar = Registrar(net, GRID, (480, 272), RegistrationConfig(second_opinion_below=0.0))
    image = np.zeros((540, 960, 3), np.uint8)
    regs = registrar.register_batch([image, image])
    assert net.calls == [(2, 3, 272, 480)]
    assert all(r.ok and r.image_size == SIZE for r in regs)
    assert _errors(regs, [original, original]).max() < 3.0
    assert set(regs[0].timings_ms) >= {"network", "softmax", "keypoints", "homography", "camera"}
    half = registrar.register_batch([np.zeros((270, 480, 3), np.uint8)])[0]
    assert half.ok and half.image_size == (480, 270)
    assert _errors([half], [original.scaled(0.5, (480, 270))], (480, 270)).max() < 3.0
    with pytest.raises(InputError, match="image 0"):
        registrar.register(np.zeros((540, 960), np.uint8))


def test_bundled_weights_path_names_the_missing_file(monkeypatch, tmp_path):
    import kalicalib.network.meta as meta

    monkeypatch.setattr(meta, "BUNDLED_WEIGHTS", tmp_path / "assets" / "model.pt")
    with pytest.raises(InputError, match="no bundled model"):
        bundled_weights_path()
    with pytest.raises(InputError, match="weights not found"):
        Registrar.from_checkpoint(tmp_path / "missing.pt")


def test_registrar_meta_sets_grid_normalisation_and_fallback():
    fallback = _broadcast_camera()
    from kalicalib.challenge import camera_to_entry

    meta = {"grid": {"court": "fiba", "rows": 7, "cols": 13}, "input_size": [64, 32],
            "mean_camera": camera_to_entry(fallback), "normalize": "none"}
    registrar = Registrar.from_meta(lambda x: x, meta)
    image = np.full((40, 80, 3), 255, np.uint8)
    np.testing.assert_allclose(registrar.preprocess([image]), 1.0)
    assert registrar.fallback_camera is not None and registrar.grid == GRID
    meta["normalize"] = "imagenet"
    x = Registrar.from_meta(lambda x: x, meta).preprocess([np.zeros_like(image)])
    np.testing.assert_allclose(x[0, :, 0, 0], [-0.485 / 0.229, -0.456 / 0.224, -0.406 / 0.225],
                               rtol=1e-5)
    with pytest.raises(InputError, match="normalize"):
        Registrar.from_meta(lambda x: x, {**meta, "normalize": "minmax"})
    with pytest.raises(InputError, match="grid"):
        Registrar.from_meta(lambda x: x, {**meta, "grid": {"court": "fiba", "sampling": "x"}})


@pytest.mark.parametrize("kwargs, match", [
    ({"decoder": "mean"}, "decoder"), ({"min_points": 3}, "min_points"),
    ({"min_distance_cm": 2000.0}, "min_distance_cm"), ({"ransac_threshold_px": 0}, "ransac"),
    ({"rescue_below": 1.5}, "rescue_below"), ({"last_try_ransac_px": -1.0}, "last_try"),
])
def test_registration_config_rejects_bad_values(kwargs, match):
    with pytest.raises(InputError, match=match):
        RegistrationConfig(**kwargs)
