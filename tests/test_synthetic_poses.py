"""The synthetic pose sampler and real pose pools."""

from __future__ import annotations

import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.challenge import write_ground_truth
from kalicalib.errors import InputError
from kalicalib.synthetic import PoseConfig, PosePool, PoseSampler
from kalicalib.synthetic.posestats import (
    STAT_NAMES,
    court_share,
    pose_statistics,
    tilt_deg,
)
from kalicalib.views import px_per_m_at


@pytest.fixture(scope="module")
def sampled():
    sampler = PoseSampler(seed=0)
    return [sampler.view(i) for i in range(240)]


def test_sampler_medians_match_the_real_pool(sampled, real_cameras):
    """Focal length, tilt, visible grid points and court share: medians within 25 %."""
    ours = pose_statistics([v.camera for v in sampled])
    real = pose_statistics(real_cameras)
    for name in STAT_NAMES:
        a, b = np.median(ours[name]), np.median(real[name])
        assert abs(a - b) <= 0.25 * abs(b), f"{name}: sampler median {a:.3g}, real {b:.3g}"


def test_raw_cameras_stay_in_the_real_ranges(sampled):
    config = PoseConfig()
    for view in sampled[::2]:
        raw = view.raw
        C = raw.C
        assert config.centre_x_cm[0] - 31 <= C[0] <= config.centre_x_cm[1] + 31
        assert config.centre_y_cm[0] <= C[1] <= config.centre_y_cm[1]
        assert config.centre_z_cm[0] <= C[2] <= config.centre_z_cm[1]
        assert config.tilt_deg[0] - 1e-6 <= tilt_deg(raw) <= config.tilt_deg[1] + 1e-6
        pan = np.degrees(np.arctan2(raw.R[2, 1], raw.R[2, 0]))
        lo, hi = config.pan_left_deg if view.camera_index == 0 else config.pan_right_deg
        assert lo - 1e-6 <= pan <= hi + 1e-6
        w, h = raw.image_size
        assert np.allclose(raw.K[:2, 2], [(w - 1) / 2, (h - 1) / 2])  # centred raw sensor


def test_views_are_challenge_crops_of_the_raw_frame(sampled):
    cx = []
    for view in sampled:
        A = view.crop
        assert np.allclose(view.camera.K, A @ view.raw.K)
        assert np.allclose(view.camera.R, view.raw.R) and np.allclose(view.camera.T, view.raw.T)
        assert view.camera.image_size == (960, 540)
        # the crop is centred on a court point at 40–120 px/m
        centre = view.camera.image_to_floor(np.array([[479.5, 269.5]]))[0][0]
        assert 375 - 1 <= centre[1] <= 1125 + 1
        assert 40 - 1e-6 <= px_per_m_at(view.camera, centre) <= 120 + 1e-6
        cx.append(view.camera.K[0, 2])
    cx = np.array(cx)
    assert (cx < 0).any() and (cx > 960).any(), "principal points should leave the image"


def test_sampler_is_deterministic_and_sizes_scale():
    a, b = PoseSampler(seed=11), PoseSampler(seed=11)
    assert np.array_equal(a.view(5).camera.P, b.view(5).camera.P)
    assert not np.allclose(a.view(5).camera.P, PoseSampler(seed=12).view(5).camera.P)
    small = PoseSampler(seed=11, size=(320, 180)).view(5).camera
    big = a.view(5).camera
    X = np.array([[700.0, 500.0], [1400.0, 750.0]])
    assert np.allclose((small.court_to_image(X)[0] + 0.5) * 3, big.court_to_image(X)[0] + 0.5)
    assert a.view(5, epoch=1).camera.P.tobytes() != a.view(5).camera.P.tobytes()


def test_lens_distortion_is_in_the_real_range():
    sampler = PoseSampler(seed=3, config=PoseConfig(lens_probability=1.0))
    k1 = np.array([sampler.view(i).camera.kc[0] for i in range(20)])
    assert np.all((k1 >= -0.12) & (k1 <= -0.05))
    assert np.all(PoseSampler(seed=3).view(0).camera.kc == 0)


def _pool_cameras():
    base = PoseSampler(seed=21)
    return [base.view(i).camera for i in range(6)]


def test_pool_reads_a_challenge_file_in_order(tmp_path):
    cameras = _pool_cameras()
    path = tmp_path / "gt.json"
    write_ground_truth(path, cameras)
    pool = PosePool.from_file(path)
    assert len(pool) == 6
    for i in range(8):
        assert np.allclose(pool.view(i).camera.P, cameras[i % 6].P)
    half = PosePool.from_file(path, size=(480, 270))
    assert half.view(0).camera.image_size == (480, 270)
    assert np.isclose(half.view(0).camera.K[0, 0], cameras[0].K[0, 0] / 2)


def test_pool_flip_and_rezoom_multiply_it():
    cameras = _pool_cameras()
    pool = PosePool(cameras, flip=True, rezoom=(0.8, 1.25), seed=2)
    flipped = changed = 0
    for i in range(24):
        cam = pool.view(i).camera
        src = cameras[i % 6]
        assert cam.image_size == (960, 540)
        if not np.allclose(cam.R, src.R):
            flipped += 1
            assert np.allclose(cam.R, src.flipped(2800.0, 960).R)
        if not np.allclose(cam.K, src.K) and np.allclose(cam.R, src.R):
            changed += 1
        # re-zoomed views stay challenge-like: some court in view
        assert court_share(cam) > 0
    assert 4 <= flipped <= 20 and changed > 0


def test_empty_pool_is_an_input_error():
    with pytest.raises(InputError, match="no cameras"):
        PosePool([])


def test_pose_statistics_on_a_known_camera():
    cam = Camera.look_at([1400, 3000, -1000], [1400, 750, 0], focal_px=900,
                         image_size=(960, 540))
    stats = pose_statistics([cam])
    assert np.isclose(stats["tilt_deg"][0], np.degrees(np.arctan2(1000, 2250)))
    assert stats["focal_px"][0] == 900
    assert 0.2 < stats["court_share"][0] < 1.0
    assert 10 <= stats["visible_grid_points"][0] <= 91
