"""Training logs: the metrics CSV, optional TensorBoard and the progress bar (the curves PNG
is :func:`kalicalib.viz.plots.plot_curves`)."""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

from tqdm import tqdm

from ..files import write_text

CSV_FIELDS = ("epoch", "step", "lr", "train_loss", "img_per_s", "epoch_s", "val_loss",
              "val_mse_cm", "val_median_cm", "val_fallback", "val_n")


class MetricsLog:
    """CSV (rewritten atomically from the history) and optional TensorBoard."""

    def __init__(self, out_dir: Path, tensorboard):
        self.path = out_dir / "metrics.csv"
        self.writer = None
        if tensorboard in (True, "auto", "true"):
            try:
                from torch.utils.tensorboard import SummaryWriter
                self.writer = SummaryWriter(str(out_dir / "tensorboard"))
            except ImportError:
                if tensorboard is True or tensorboard == "true":
                    print("kalicalib train: tensorboard is not installed "
                          "(pip install kalicalib[tensorboard]); logging to CSV only",
                          file=sys.stderr)

    def write(self, history: list[dict]) -> None:
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(history)
        write_text(self.path, buffer.getvalue())
        if self.writer is not None and history:
            row = history[-1]
            for key, value in row.items():
                if key not in ("epoch", "step") and isinstance(value, (int, float)):
                    self.writer.add_scalar(key, value, row["epoch"])
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def progress_bar(enabled: bool, total: int, initial: int):
    if not enabled:
        return None
    return tqdm(total=total, initial=initial, unit="step", desc="train", dynamic_ncols=True)
