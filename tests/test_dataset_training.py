"""TrainingDataset (resize, augmentation, targets, determinism) and source mixes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import ListFrames, fixture_camera, write_kaggle_fixture
from torch.utils.data import DataLoader

from kalicalib.camera import Camera
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.augment import NO_AUGMENT, AugmentConfig
from kalicalib.datasets.base import Frame
from kalicalib.datasets.challenge_views import ChallengeViews
from kalicalib.datasets.dsr import DeepSportDataset
from kalicalib.datasets.targets import project_keypoints
from kalicalib.datasets.training import ConcatFrames, MixedFrames, TrainingDataset
from kalicalib.errors import InputError
from kalicalib.network.inputs import denormalize_rgb
from kalicalib.synthetic.blank import render_blank_court
from kalicalib.views import resize_frame

INPUT = (320, 180)


def _frames(n=4, size=(400, 225), tag="f"):
    frames = []
    for i in range(n):
        cam = Camera.look_at([1400 + 30 * i, 3100, -1000], [700 + 400 * i, 700, 0],
                             focal_px=0.9 * size[0], image_size=size)
        frames.append(Frame(render_blank_court(cam, size), cam, f"{tag}{i}"))
    return ListFrames(frames)


def test_item_contract():
    data = TrainingDataset(_frames(), input_size=INPUT)
    item = data[0]
    K = PAPER_GRID.n_keypoints
    assert item["image"].shape == (3, 180, 320) and item["image"].dtype == torch.float32
    assert item["target"].shape == (K + 1, 45, 80) and item["target"].dtype == torch.float32
    assert item["keypoints_px"].shape == (K, 2) and item["keypoints_px"].dtype == torch.float32
    assert item["visible"].shape == (K,) and item["visible"].dtype == torch.bool
    assert item["disk_complete"].dtype == torch.bool
    assert item["P"].shape == (3, 4) and item["P"].dtype == torch.float64
    assert item["key"] == "f0" and len(data) == 4
    assert item["visible"].sum() >= 4
    # ImageNet-normalised: roughly zero-mean, not in [0, 1]
    assert item["image"].min() < -0.5


def test_resize_updates_the_camera():
    source = _frames(size=(490, 410))  # another aspect ratio than the input
    frame = source[1]
    image, camera = resize_frame(frame.image, frame.camera, INPUT)
    assert image.shape == (180, 320, 3) and camera.image_size == INPUT
    original, ok = project_keypoints(frame.camera, PAPER_GRID, (490, 410))
    moved, _ = camera.world_to_image(PAPER_GRID.points_cm)
    sx, sy = 320 / 490, 180 / 410
    expected = np.column_stack([sx * (original[:, 0] + 0.5) - 0.5,
                                sy * (original[:, 1] + 0.5) - 0.5])
    assert np.abs(moved[ok] - expected[ok]).max() < 0.01
    item = TrainingDataset(source, input_size=INPUT, augment=NO_AUGMENT).sample(1)
    np.testing.assert_allclose(item["keypoints_px"][ok], expected[ok], atol=1e-3)
    np.testing.assert_array_equal(item["image_rgb"], image[..., ::-1])


def test_flipped_items_carry_the_flipped_camera():
    data = TrainingDataset(_frames(), input_size=INPUT, augment=AugmentConfig(color_jitter=False))
    clean = TrainingDataset(_frames(), input_size=INPUT, augment=NO_AUGMENT)
    seen = set()
    for i in range(4):
        for epoch in range(4):
            data.set_epoch(epoch)
            s, c = data.sample(i), clean.sample(i)
            seen.add(s["flipped"])
            if s["flipped"]:
                np.testing.assert_array_equal(s["image_rgb"], c["image_rgb"][:, ::-1])
                perm = PAPER_GRID.mirror_permutation
                want = c["keypoints_px"][perm].copy()
                want[:, 0] = INPUT[0] - 1 - want[:, 0]
                ok = c["visible"][perm]
                np.testing.assert_array_equal(s["visible"], ok)
                assert np.abs(s["keypoints_px"][ok] - want[ok]).max() < 0.01
                np.testing.assert_allclose(
                    s["target"][:-1], c["target"][:-1][perm][:, :, ::-1])
            else:
                np.testing.assert_array_equal(s["image_rgb"], c["image_rgb"])
    assert seen == {True, False}


def test_items_are_pure_functions_of_seed_epoch_index():
    source = _frames()
    data = TrainingDataset(source, input_size=INPUT, seed=3)
    a = data[2]
    np.testing.assert_array_equal(data[2]["image"], a["image"])
    data.set_epoch(1)
    assert source.epochs == [1]
    b = data[2]
    assert not torch.equal(a["image"], b["image"])
    data.set_epoch(0)
    np.testing.assert_array_equal(data[2]["image"], a["image"])
    other = TrainingDataset(_frames(), input_size=INPUT, seed=4)
    assert not torch.equal(other[2]["image"], a["image"])
    plain = TrainingDataset(_frames(), input_size=INPUT,
                            augment=AugmentConfig(False, False, normalize=False))
    rgb = denormalize_rgb(plain[2]["image"].numpy(), imagenet=False)
    np.testing.assert_array_equal(rgb, plain.sample(2)["image_rgb"])


def test_dataloader_workers_are_deterministic(tmp_path):
    write_kaggle_fixture(tmp_path)
    views = ChallengeViews(DeepSportDataset(tmp_path, "all"), out_size=(320, 180), fixed=False)
    data = TrainingDataset(views, input_size=INPUT, seed=1)
    data.set_epoch(2)
    direct = [data[i] for i in range(len(data))]
    loader = DataLoader(data, batch_size=2, num_workers=2, shuffle=False)
    batches = list(loader)
    images = torch.cat([b["image"] for b in batches])
    targets = torch.cat([b["target"] for b in batches])
    assert torch.equal(images, torch.stack([d["image"] for d in direct]))
    assert torch.equal(targets, torch.stack([d["target"] for d in direct]))
    assert [k for b in batches for k in b["key"]] == [d["key"] for d in direct]
    # challenge views have kc = 0 cameras, so P alone reproduces the keypoints
    X = np.column_stack([PAPER_GRID.points_cm, np.ones(PAPER_GRID.n_keypoints)])
    for d in direct:
        ok = d["visible"].numpy()
        uvw = X[ok] @ d["P"].numpy().T
        assert np.abs(uvw[:, :2] / uvw[:, 2:] - d["keypoints_px"].numpy()[ok]).max() < 1e-3


def test_concat_and_mixed_frames():
    a, b = _frames(3, tag="a"), _frames(2, tag="b")
    both = ConcatFrames([a, b])
    assert len(both) == 5 and [both[i].key for i in range(5)] == ["a0", "a1", "a2", "b0", "b1"]
    with pytest.raises(IndexError):
        both[5]
    both.set_epoch(3)
    assert a.epochs == [3] and b.epochs == [3]
    only_a = MixedFrames([a, b], [1.0, 0.0], length=20)
    assert all(only_a[i].key.startswith("a") for i in range(20))
    mix = MixedFrames([a, b], [0.5, 0.5], length=200, seed=2)
    keys = [mix.locate(i) for i in range(200)]
    assert keys == [mix.locate(i) for i in range(200)]
    share_b = np.mean([w for w, _ in keys])
    assert 0.35 < share_b < 0.65
    mix.set_epoch(1)
    assert [mix.locate(i) for i in range(200)] != keys
    with pytest.raises(InputError, match="weights"):
        MixedFrames([a, b], [0.0, 0.0])
    data = TrainingDataset(mix, input_size=INPUT)
    assert data[0]["key"][0] in "ab"


def test_bad_input_size_is_rejected():
    with pytest.raises(InputError, match="multiple of the heatmap stride"):
        TrainingDataset(_frames(), input_size=(321, 180))


def test_distorted_frames_get_distorted_targets():
    camera = fixture_camera(0, 0)
    frame = Frame(render_blank_court(camera, camera.image_size), camera, "d")
    item = TrainingDataset(ListFrames([frame]), input_size=(488, 408), augment=NO_AUGMENT).sample(0)
    resized = resize_frame(frame.image, camera, (488, 408))[1]
    assert resized.has_distortion
    want, ok = project_keypoints(resized, PAPER_GRID, (488, 408))
    np.testing.assert_allclose(item["keypoints_px"][ok], want[ok], atol=1e-3)


def test_synthetic_instants_through_the_real_pipeline(tmp_path):
    """The synthetic engine's Kaggle-layout writer, read back by the real-data pipeline."""
    instants = pytest.importorskip("kalicalib.synthetic.instants",
                                   reason="the synthetic engine has no instants writer")
    from kalicalib.synthetic import SyntheticRenderer

    instants.write_instants(tmp_path, SyntheticRenderer(seed=3, size=INPUT), 2, progress=False)
    raw = DeepSportDataset(tmp_path, "all")
    assert len(raw) == 2 and len(DeepSportDataset(tmp_path, "train")) == 0  # outside the folds
    frame = raw[0]
    assert frame.camera.image_size == (frame.image.shape[1], frame.image.shape[0])
    # a third of the 960×540 view size, so a third of the challenge's px/m keeps its field
    views = ChallengeViews(raw, out_size=INPUT, fixed=True, px_per_m_range=(40 / 3, 40))
    data = TrainingDataset(views, input_size=INPUT, augment=NO_AUGMENT)
    for i in range(2):
        s = data.sample(i)
        assert s["visible"].sum() >= 4
        drawn = s["target"][:-1].sum(axis=(1, 2)) > 0
        np.testing.assert_array_equal(drawn, s["visible"])
