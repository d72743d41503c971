"""The GPU run's validation: the fixed tuning-style sets, rendered once in parallel, and
their per-set and pooled registration error (``kalicalib.training.evaluate``, each set on
its own court)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from torch.utils.data import DataLoader, Dataset

from stream import VAL_SETS, collate, network_batch, validation_sets, worker_init

from kalicalib.court import court_named
from kalicalib.training import evaluate
from kalicalib.views import recentred


class _Indexed(Dataset):
    """(set name, item) of every validation set, for one parallel DataLoader pass."""

    def __init__(self, sets: dict):
        self.pairs = [(name, i) for name, items in sets.items() for i in range(len(items))]
        self.sets = sets

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, k: int):
        name, i = self.pairs[k]
        return name, self.sets[name][i]


def render_validation(config, pool: Path, per_set: int, workers: int) -> dict:
    """Set name → list of compact items, rendered once by ``workers`` processes."""
    sets = validation_sets(config, pool, per_set)
    out = {name: [] for name in sets}
    loader = DataLoader(_Indexed(sets), batch_size=None, num_workers=workers,
                        worker_init_fn=worker_init)
    for name, item in loader:
        out[name].append(item)
    return out



class _Batches:
    """Validation batches on the device, in the fields ``kalicalib.training.evaluate`` reads."""

    def __init__(self, items, batch, n_channels, dev, channels_last):
        self.items, self.batch, self.c = items, batch, n_channels
        self.dev, self.channels_last = dev, channels_last

    def __iter__(self):
        for start in range(0, len(self.items), self.batch):
            chunk = collate(self.items[start:start + self.batch])
            x, y = network_batch(chunk, self.c, self.dev, channels_last=self.channels_last)
            yield {"image": x, "target": y, "P": chunk["P"], "key": chunk["key"]}


def validate(model, criterion, config, val_items, dev, dtype, channels_last, mean_camera,
             batch) -> dict:
    """Per-set and pooled validation (the registration without the image, as training
    validates); ``mean_cm`` is the pooled mean over all frames."""
    out, errors_sum, n = {"sets": {}}, 0.0, 0
    for name, items in val_items.items():
        court = court_named(VAL_SETS[name][0])
        grid = dataclasses.replace(config.grid, court=court)
        fallback = recentred(mean_camera, court, config.grid.court) if mean_camera else None
        r = evaluate(model, _Batches(items, batch, config.grid.n_channels, dev, channels_last),
                     criterion, grid, config.input_size, dev, fallback, dtype)
        if not r:
            continue
        out["sets"][name] = {"mean_cm": r["val_mse_cm"], "median_cm": r["val_median_cm"],
                             "fallback": r["val_fallback"], "loss": r["val_loss"], "n": r["val_n"]}
        errors_sum += r["val_mse_cm"] * r["val_n"]
        n += r["val_n"]
    out["mean_cm"] = errors_sum / n if n else math.inf
    out["n"] = n
    model.train()
    return out
