"""Synthetic broadcast video sequences: shots and cuts, bounded head motion, the court always
in view, no flicker, and ``kalicalib render --sequence`` on disk."""

from __future__ import annotations

import dataclasses
import itertools
import json

import cv2
import numpy as np
import pytest

from kalicalib.challenge import read_ground_truth
from kalicalib.cli import main
from kalicalib.errors import InputError
from kalicalib.synthetic.appearance import AppearanceConfig
from kalicalib.synthetic.photometry import (apply_held_photometry, apply_photometry,
                                            sample_held_photometry)
from kalicalib.synthetic.sequence import (SequenceConfig, cuts_of, follow, plan_sequence,
                                          render_sequence, sequence_arena, sequence_cameras,
                                          view_problem)
from kalicalib.video.io import FrameSource
from kalicalib.views import px_per_m_at, visible_sideline_x_range

SMALL = SequenceConfig(n_frames=40, size=(320, 180), n_shots=3, min_shot_frames=12)
CLIP = SequenceConfig(n_frames=30, size=(256, 144), n_shots=3, min_shot_frames=8)


@pytest.fixture(scope="module")
def plans():
    return {seed: plan_sequence(seed, SMALL) for seed in (3, 4, 5)}


@pytest.fixture(scope="module")
def frames():
    """Every frame of one short sequence: (index, image, camera, shot)."""
    return list(render_sequence(7, CLIP))


def _angles(camera):
    """(pan, tilt, roll) in degrees of a camera made by the sequence (poses._rotation)."""
    z = camera.R[2]
    tilt = np.degrees(np.arcsin(z[2]))
    roll = np.degrees(np.arcsin(-camera.R[0, 2] / np.cos(np.radians(tilt))))
    return np.degrees(np.arctan2(z[1], z[0])), tilt, roll


def test_a_sequence_is_a_pure_function_of_its_seed(frames):
    a, shots_a = sequence_cameras(7, CLIP)
    assert shots_a == [f[3] for f in frames]
    assert all(np.array_equal(x.P, f[2].P) for x, f in zip(a, frames))
    c, _ = sequence_cameras(12, CLIP)
    assert not np.allclose(a[0].P, c[0].P)
    again = itertools.islice(render_sequence(7, CLIP), 3)
    assert all(np.array_equal(x[1], f[1]) for x, f in zip(again, frames))


def test_sequences_sharing_an_arena_seed_are_games_in_one_venue():
    venue = dataclasses.replace(CLIP, arena_seed=99)
    a, b, own = sequence_arena(7, venue), sequence_arena(12, venue), sequence_arena(7, CLIP)
    look = (lambda arena: (arena.team_bgr, arena.wall_bgr, arena.board_far_cm,
                           arena.stand_depth_cm))
    assert look(a) == look(b) and look(a) != look(own)
    assert np.array_equal(a.floor.image, b.floor.image)
    # the games differ: other camera plans
    assert not np.allclose(sequence_cameras(7, venue)[0][0].P, sequence_cameras(12, venue)[0][0].P)


@pytest.mark.parametrize("n_shots, n_frames, min_shot", [(3, 40, 12), (1, 30, 30), (4, 90, 20)])
def test_shots_and_cuts_are_as_configured(n_shots, n_frames, min_shot):
    config = SequenceConfig(n_frames=n_frames, size=(160, 90), n_shots=n_shots,
                            min_shot_frames=min_shot, players=0)
    cameras, shots = sequence_cameras(2, config)
    assert len(cameras) == len(shots) == n_frames
    cuts = cuts_of(shots)
    assert len(cuts) == n_shots - 1
    assert sorted(set(shots)) == list(range(n_shots)) and shots == sorted(shots)
    lengths = np.diff([0, *cuts, n_frames])
    assert lengths.min() >= min_shot and lengths.sum() == n_frames


def test_the_camera_centre_is_fixed_within_a_shot_and_moves_at_a_cut(plans):
    for plan in plans.values():
        centres = np.array([c.C for c in plan.cameras])
        shots = np.array(plan.shots)
        for s in range(SMALL.n_shots):
            assert np.ptp(centres[shots == s], axis=0).max() < 1e-6
            C = centres[shots == s][0]
            rig = SMALL.rig
            assert rig.centre_x_cm[0] <= C[0] <= rig.centre_x_cm[1]
            assert rig.centre_y_cm[0] <= C[1] <= rig.centre_y_cm[1]
            assert rig.centre_z_cm[0] <= C[2] <= rig.centre_z_cm[1]
        for cut in cuts_of(plan.shots):
            assert np.linalg.norm(centres[cut] - centres[cut - 1]) >= SMALL.min_camera_move_cm


def test_head_motion_is_bounded_and_smooth(plans):
    dt = 1 / SMALL.fps
    for plan in plans.values():
        shots = np.array(plan.shots)
        angles = np.array([_angles(c) for c in plan.cameras])
        log_f = np.log([c.K[0, 0] for c in plan.cameras])
        for s in range(SMALL.n_shots):
            pan, tilt, roll = angles[shots == s].T
            assert np.abs(np.diff(pan)).max() <= SMALL.max_pan_speed_deg_s * dt + 1e-6
            assert np.abs(np.diff(tilt)).max() <= SMALL.max_tilt_speed_deg_s * dt + 1e-6
            accel = SMALL.max_angular_accel_deg_s2 * dt * dt + 1e-6
            assert np.abs(np.diff(pan, 2)).max() <= accel
            assert np.abs(np.diff(tilt, 2)).max() <= accel
            assert np.abs(np.diff(log_f[shots == s])).max() <= SMALL.max_zoom_rate * dt + 1e-9
            assert np.ptp(roll) < 1e-6 and abs(roll[0]) <= SMALL.max_roll_deg + 1e-9
        # consecutive rotations within a shot: pan then tilt, never more than both bounds
        for a, b, same in zip(plan.cameras, plan.cameras[1:], shots[1:] == shots[:-1]):
            if same:
                cos = (np.trace(b.R @ a.R.T) - 1) / 2
                step = np.degrees(np.arccos(np.clip(cos, -1, 1)))
                assert step <= (SMALL.max_pan_speed_deg_s + SMALL.max_tilt_speed_deg_s) * dt


def test_pinhole_cameras_with_a_centred_principal_point(plans):
    w, h = SMALL.size
    for plan in plans.values():
        for cam in plan.cameras:
            assert cam.image_size == (w, h)
            assert np.allclose(cam.K[:2, 2], [(w - 1) / 2, (h - 1) / 2])
            assert cam.K[0, 0] == cam.K[1, 1] and cam.K[0, 1] == 0
            assert not cam.has_distortion and np.all(cam.kc == 0)


def test_every_frame_shows_the_court_at_the_trained_resolution(plans):
    lo, hi = SMALL.px_per_m
    for plan in plans.values():
        for cam, play in zip(plan.cameras, plan.play_cm):
            assert view_problem(cam, SMALL) is None
            span = visible_sideline_x_range(cam)
            assert span is not None and span[1] - span[0] >= 300
            axis = cam.R[2]
            hit = cam.C + (-cam.C[2] / axis[2]) * axis
            assert -300 < hit[0] < 3100 and -150 < hit[1] < 1500
            ppm = px_per_m_at(cam, hit[:2]) * 960 / SMALL.size[0]
            assert 0.99 * lo <= ppm <= 1.01 * hi
            # the play point is in view
            (u, v), = cam.court_to_image(play[None])[0]
            assert 0 <= u < SMALL.size[0] and 0 <= v < SMALL.size[1]


def test_frames_change_little_within_a_shot_and_a_lot_at_a_cut(frames):
    small = [cv2.resize(f[1], (32, 18), interpolation=cv2.INTER_AREA).astype(float)
             for f in frames]
    within, across, brightness = [], [], []
    for (i, image, _, shot), (_, previous, _, shot_before) in zip(frames[1:], frames):
        change = np.abs(small[i] - small[i - 1]).mean()
        if shot == shot_before:
            within.append(change)
            brightness.append(abs(image.mean() - previous.mean()))
        else:
            across.append(change)
    assert len(across) == CLIP.n_shots - 1
    assert min(across) > 3 * max(within)
    assert max(brightness) < 2.0  # no flicker: the photometry is held over the shot


def test_held_photometry_redraws_only_the_noise():
    appearance = AppearanceConfig(families="holdout")
    image = np.full((90, 160, 3), 120, np.uint8)
    held = sample_held_photometry(np.random.default_rng(1), (160, 90), appearance)
    a = apply_held_photometry(image, np.random.default_rng(2), held)
    b = apply_held_photometry(image, np.random.default_rng(3), held)
    assert not np.array_equal(a, b)  # fresh sensor noise
    assert abs(a.astype(float).mean() - b.astype(float).mean()) < 0.5
    blurred = apply_held_photometry(image, np.random.default_rng(2), held, blur_px=5)
    assert blurred.shape == image.shape
    # the per-frame photometry of still frames is unchanged by the split
    out, blur = apply_photometry(image, np.random.default_rng(5), appearance)
    assert out.shape == image.shape and blur >= 0


def test_follow_keeps_its_speed_and_acceleration_bounds():
    target = np.repeat([[0.0, 0.0], [500.0, 300.0], [-200.0, 100.0]], 40, axis=0)
    path = follow(target, 0.04, 2.0, 300.0, 400.0, feed_forward=False)
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.04
    accel = np.linalg.norm(np.diff(path, 2, axis=0), axis=1) / 0.04 ** 2
    assert speed.max() <= 300.0 + 1e-6 and accel.max() <= 400.0 + 1e-6
    assert np.array_equal(path[0], target[0])


@pytest.mark.parametrize("kwargs, message", [
    ({"n_frames": 20, "n_shots": 3, "min_shot_frames": 10}, "cannot hold 3 shots"),
    ({"size": (321, 180)}, "even"),
    ({"fps": 29.97}, "whole number"),
    ({"families": "bogus"}, "families"),
    ({"px_per_m": (120.0, 40.0)}, "px_per_m"),
])
def test_bad_configs_are_input_errors(kwargs, message):
    with pytest.raises(InputError, match=message):
        SequenceConfig(**kwargs)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("sequences")
    assert main(["render", "--sequence", "2", "--frames", "24", "--shots", "2", "--size",
                 "192x108", "--seed", "8", "--out", str(out), "--quiet"]) == 0
    return out


def test_the_cli_writes_video_ground_truth_and_sequence_json(written):
    config = SequenceConfig(n_frames=24, size=(192, 108), n_shots=2, min_shot_frames=12)
    for k in range(2):
        folder = written / f"seq_{k:03d}"
        cameras, shots = sequence_cameras(8 + k, config)
        source = FrameSource(folder / "sequence.mp4")
        decoded = list(source.frames())
        assert source.size == (192, 108) and source.fps == 25
        assert [f.index for f in decoded] == list(range(24))
        assert all(f.image.shape == (108, 192, 3) for f in decoded)
        size, truth = read_ground_truth(folder / "ground_truth.json")
        assert size == (192, 108) and len(truth) == 24
        assert all(np.allclose(a.P, b.P, rtol=1e-9) for a, b in zip(truth, cameras))
        record = json.loads((folder / "sequence.json").read_text())
        assert record["fps"] == 25 and record["size"] == [192, 108]
        assert record["n_frames"] == 24 and record["seed"] == 8 + k
        assert record["families"] == "holdout" and record["cuts"] == cuts_of(shots)
        assert len(record["cuts"]) == 1
        for i, entry in enumerate(record["frames"]):
            assert entry["frame"] == i and entry["time_s"] == pytest.approx(i / 25)
            assert entry["shot"] == shots[i]
            assert np.allclose(np.reshape(entry["camera"]["P"], (3, 4)), truth[i].P)
        if k == 0:  # the video holds the rendered frames, in order (H.264: close, not equal)
            rendered = next(itertools.islice(render_sequence(8, config), 2, None))[1]
            errors = [np.abs(f.image.astype(float) - rendered).mean() for f in decoded[:5]]
            assert int(np.argmin(errors)) == 2 and errors[2] < 6.0
    assert not list(written.rglob("*.tmp"))


@pytest.mark.parametrize("argv, message", [
    (["--sequence", "0"], "--sequence: must be ≥ 1"),
    (["--sequence", "1", "--random", "2"], "not allowed with"),
    (["--sequence", "1", "--frames", "3", "--shots", "2"], "2 frames per shot"),
    (["--sequence", "1", "--size", "321x180"], "even"),
    (["--sequence", "1", "--write-instants"], "do not apply to --sequence"),
    (["--random", "2", "--frames", "30"], "--sequence only"),
    (["--random", "2", "--arena-seed", "3"], "--sequence only"),
    (["--sequence", "1", "--fps", "0"], "--fps: must be ≥ 1"),
])
def test_bad_sequence_options_are_one_line_errors(tmp_path, capsys, argv, message):
    assert main(["render", *argv, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err
    assert not (tmp_path / "o").exists()
