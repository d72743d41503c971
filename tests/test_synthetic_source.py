"""SyntheticFrames: the FrameSource protocol and torch DataLoader workers."""

from __future__ import annotations

import numpy as np
import pytest

from kalicalib.datasets.base import Frame, FrameSource
from kalicalib.errors import InputError
from kalicalib.synthetic import SyntheticFrames

torch = pytest.importorskip("torch", reason="torch is not installed")


def _keep(batch):
    return batch


def test_is_a_frame_source_and_a_torch_dataset():
    frames = SyntheticFrames(4, seed=1, size=(160, 96))
    assert isinstance(frames, FrameSource)
    assert isinstance(frames, torch.utils.data.Dataset)
    assert len(frames) == 4
    frame = frames[0]
    assert isinstance(frame, Frame)
    assert frame.image.shape == (96, 160, 3) and frame.image.dtype == np.uint8
    assert frame.camera.image_size == (160, 96)
    assert frames[-1].key == frames[3].key
    with pytest.raises(IndexError):
        frames[4]


def test_epochs_change_frames_and_are_reproducible():
    frames = SyntheticFrames(3, seed=2, size=(160, 96))
    first = frames[1].image
    frames.set_epoch(1)
    other = frames[1]
    assert other.image.tobytes() != first.tobytes()
    again = SyntheticFrames(3, seed=2, size=(160, 96))
    again.set_epoch(1)
    assert again[1].image.tobytes() == other.image.tobytes()
    assert np.array_equal(again[1].camera.P, other.camera.P)


def test_dataloader_with_two_workers_gives_the_same_frames():
    frames = SyntheticFrames(6, seed=3, size=(160, 96))
    loader = torch.utils.data.DataLoader(frames, batch_size=2, num_workers=2,
                                         collate_fn=_keep)
    got = [f for batch in loader for f in batch]
    assert len(got) == 6
    for i, f in enumerate(got):
        ref = frames[i]
        assert f.key == ref.key
        assert f.image.tobytes() == ref.image.tobytes()
        assert np.array_equal(f.camera.P, ref.camera.P)


def test_needs_at_least_one_frame():
    with pytest.raises(InputError, match="n:"):
        SyntheticFrames(0)
