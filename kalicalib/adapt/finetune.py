"""One round of venue adaptation: fine-tune on pseudo-labelled frames plus synthetic replay.

The kept frames become training frames exactly like real labels (their camera → the same
disk heatmaps, :mod:`kalicalib.datasets.targets`), with the usual augmentation (optionally
a share of them cut into tighter views, :mod:`kalicalib.datasets.zoom`); a share of
every batch (``replay_share``) is freshly rendered synthetic frames in the training
appearance families, so that the model does not forget what it knew. The round runs the
project's training loop (:func:`kalicalib.training.train`): resumable per epoch, release
file ``model.pt`` at the end, curves. Its length follows the time budget: the training speed
is measured first (a few steps on this device) and the round sees as many images as fit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..camera import Camera
from ..court import FIBA, CourtSpec
from ..datasets.base import Frame
from ..datasets.training import MixedFrames
from ..datasets.zoom import ZoomConfig, ZoomedViews
from ..errors import InputError, check_config
from ..files import quoted, read_image
from ..network.meta import ModelMeta, weights_reference
from ..network.model import KaliCalibNet
from ..network.weights import load_checkpoint, save_release
from ..synthetic import AppearanceConfig, SyntheticFrames
from ..training import train
from ..training.config import TrainConfig, config_from_dict


@dataclass(frozen=True)
class FinetuneConfig:
    replay_share: float = 0.5  # of each epoch: synthetic frames in the training families
    lr: float = 1e-4
    batch_size: int = 4
    epochs: int = 3  # per round; a kill loses at most one
    radius_hm: float = 2.5  # target disk radius, heatmap cells (the bundled model's)
    min_images: int = 64  # a round shorter than this is not worth running
    # kept frames also cut into tighter views; off: on the tuning sets it did not help
    # (docs/ADAPT.md)
    zoom: ZoomConfig = ZoomConfig(share=0.0)
    # share of the fine-tuned weights in the released model, the rest the starting weights
    # (blend_weights); 0.75 beat 1 and 0.5 on the tuning sets (docs/ADAPT.md)
    blend: float = 0.75

    def __post_init__(self):
        check_config([(0 <= self.replay_share < 1,
                       f"replay_share must lie in [0, 1), got {self.replay_share}"),
                      (0 < self.blend <= 1, f"blend must lie in (0, 1], got {self.blend}"),
                      (self.lr > 0 and self.batch_size >= 1 and self.epochs >= 1,
                       "lr > 0, batch_size ≥ 1 and epochs ≥ 1 are needed")], "FinetuneConfig")


class LabelledFrames:
    """A frame source of (image file, camera) pairs of one ``court``: pseudo-labels and exact
    labels."""

    def __init__(self, items: list[tuple[Path, Camera]], court: CourtSpec = FIBA):
        if not items:
            raise InputError("adapt: no labelled frames to train on")
        self.items, self.court = list(items), court

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, epoch: int) -> None:
        pass

    def __getitem__(self, index: int) -> Frame:
        path, camera = self.items[index]
        return Frame(read_image(path), camera, key=str(path), court=self.court)


def round_config(meta: dict, init: Path, images: int, seed: int,
                 config: FinetuneConfig = FinetuneConfig(), court: str = "fiba") -> TrainConfig:
    """The training config of one round: the weights' own network, grid and input size; the
    adapted weights list ``court`` among the courts they are trained on."""
    per_epoch = max(config.batch_size, images // config.epochs)
    courts = sorted(set(meta.get("courts") or [meta["grid"].get("court", "fiba")]) | {court})
    raw = {"name": "adapt", "seed": int(seed), "init": str(init),
           "input_size": list(meta["input_size"]), "net": {**meta["net"], "pretrained": None},
           "grid": meta["grid"], "targets": {"radius_hm": config.radius_hm},
           "optim": {"lr": config.lr, "batch_size": config.batch_size,
                     "epochs": config.epochs, "lr_drop_fraction": 2 / 3},
           "run": {"val_every": 10 ** 6, "num_workers": 1, "tensorboard": False,
                   "mean_camera_samples": 64},
           "data": {"synthetic": {"train_frames": per_epoch, "val_frames": 0,
                                  "appearance": "train",
                                  "courts": {name: 1.0 for name in courts}}}}
    return config_from_dict(raw, "adapt round")


def images_per_second(meta: dict, batch_size: int, device: str = "cpu", steps: int = 2) -> float:
    """Measured training speed (images/s) of the weights' network on ``device``."""
    net = KaliCalibNet(ModelMeta.from_dict(meta).net).to(device).train()
    w, h = meta["input_size"]
    x = torch.randn(batch_size, 3, h, w, device=device)
    optimizer = torch.optim.AdamW(net.parameters(), lr=1e-6)
    times = []
    for _ in range(steps + 1):
        start = time.perf_counter()
        optimizer.zero_grad()
        net(x).float().logsumexp(1).mean().backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return batch_size / min(times[1:])


def run_round(meta: dict, weights_in: Path, labelled: LabelledFrames, out_dir: Path,
              images: int, seed: int, config: FinetuneConfig = FinetuneConfig(),
              device: str | None = None, progress: bool = True) -> Path:
    """Fine-tune ``weights_in`` for about ``images`` training images into ``out_dir``
    (resuming a killed round there); returns ``out_dir/model.pt``."""
    train_config = round_config(meta, weights_in, images, seed, config, labelled.court.name)
    per_epoch = train_config.data.synthetic.train_frames
    sources = [ZoomedViews(labelled, config.zoom, seed) if config.zoom.share else labelled]
    weights = [1.0 - config.replay_share]
    if config.replay_share > 0:
        sources.append(SyntheticFrames(per_epoch, seed=seed, size=train_config.input_size,
                                       appearance=AppearanceConfig(families="train"),
                                       court=labelled.court))
        weights.append(config.replay_share)
    source = MixedFrames(sources, weights, length=per_epoch, seed=seed)
    train(train_config, out_dir, source, None, resume=True, progress=progress, device=device)
    return out_dir / "model.pt"


def blend_weights(start: Path, tuned: Path, out: Path, share: float) -> Path:
    """A weight-space ensemble of a fine-tuned model and the model it started from (WiSE-FT,
    Wortsman et al., CVPR 2022): every float tensor, batch-norm statistics included, is
    ``share · tuned + (1 − share) · start``; integer buffers come from ``tuned``.

    Fine-tuning from one start keeps the two models in one basin, so the blend is a model,
    not an average of two unrelated ones; it keeps more of what the start knew. Writes a
    release file (the tuned model's meta) to ``out`` and returns ``out``.
    """
    if not 0 < share <= 1:
        raise InputError(f"blend share must lie in (0, 1], got {share}")
    model, meta = load_checkpoint(tuned)
    base, _ = load_checkpoint(start)
    a, b = model.state_dict(), base.state_dict()
    if a.keys() != b.keys() or any(a[k].shape != b[k].shape for k in a):
        raise InputError(f"{quoted(start)}: not the network {quoted(tuned)} was fine-tuned from")
    model.load_state_dict({k: share * v + (1 - share) * b[k] if v.is_floating_point() else v
                           for k, v in a.items()})
    save_release(model, {**meta, "blend": {"share": share, "start": weights_reference(start)}},
                 out)
    return out


__all__ = ["FinetuneConfig", "LabelledFrames", "blend_weights", "images_per_second",
           "round_config", "run_round"]
