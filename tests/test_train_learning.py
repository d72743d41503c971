"""LEARNING TEST (the slowest training test, ~35 s on one core, budget < 3 min):
the full training loop overfits four small synthetic frames until the decoded keypoints
land within a few pixels and the registered cameras score well on the official metric."""

import numpy as np
import pytest
import torch
from helpers import BlankCourtFrames

from kalicalib.court import PAPER_GRID
from kalicalib.datasets.augment import NO_AUGMENT
from kalicalib.datasets.targets import TargetConfig
from kalicalib.datasets.training import TrainingDataset
from kalicalib.heatmaps import heatmap_to_image_px
from kalicalib.registration.keypoints import decode_keypoints
from kalicalib.training import train
from kalicalib.training.config import config_from_dict

SIZE = (128, 96)


class Repeated:
    """``repeats`` passes over a frame source per epoch (fewer per-epoch checkpoints)."""

    def __init__(self, source, repeats: int):
        self.source, self.repeats = source, repeats

    def __len__(self):
        return len(self.source) * self.repeats

    def set_epoch(self, epoch):
        self.source.set_epoch(epoch)

    def __getitem__(self, index):
        return self.source[index % len(self.source)]


@pytest.fixture(autouse=True)
def _one_thread():
    # one thread: under xdist or other load, spinning OpenMP threads slow a 2-thread run ~10×
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def test_overfits_a_handful_of_frames_to_within_a_few_pixels(tmp_path):
    frames = BlankCourtFrames(4, SIZE, seed=1)
    cfg = config_from_dict({
        "seed": 0, "input_size": list(SIZE), "net": {"width": 16},
        "targets": {"radius_hm": 1.0}, "augment": {"flip": False, "color_jitter": False},
        "optim": {"batch_size": 4, "epochs": 16, "lr": 2e-3, "lr_drop_fraction": 0.75},
        "run": {"val_every": 16, "num_workers": 0, "mean_camera_samples": 4,
                "tensorboard": False}})
    result = train(cfg, tmp_path / "run", Repeated(frames, 25), frames, progress=False)

    data = TrainingDataset(frames, PAPER_GRID, SIZE, NO_AUGMENT, TargetConfig(radius_hm=1.0))
    items = [data[i] for i in range(len(frames))]
    model = result.model.eval()
    with torch.no_grad():
        probs = model(torch.stack([it["image"] for it in items])).softmax(1).numpy()
    errors, missed = [], 0
    for p, item in zip(probs, items):
        kp = decode_keypoints(p, PAPER_GRID.n_keypoints, "argmax")
        want = item["disk_complete"].numpy()
        missed += int((want & ~kp.detected).sum())
        found = want & kp.detected
        got_px = heatmap_to_image_px(kp.points_hm[found])
        errors += list(np.linalg.norm(got_px - item["keypoints_px"].numpy()[found], axis=1))
    errors = np.array(errors)
    print(f"learning test: {len(errors)} keypoints, median {np.median(errors):.2f} px, "
          f"p90 {np.percentile(errors, 90):.2f} px, val {result.history[-1]['val_mse_cm']:.1f} cm")
    assert len(errors) > 100 and missed <= 0.05 * len(errors)
    assert np.median(errors) < 2.0, np.median(errors)
    assert np.percentile(errors, 90) < 4.0, np.percentile(errors, 90)
    # the first epoch's loss is orders of magnitude above the last one's
    assert result.history[-1]["train_loss"] < 0.05 * result.history[0]["train_loss"]
    assert result.history[-1]["val_mse_cm"] < 50.0, result.history[-1]
