"""Training logs: the metrics CSV, optional TensorBoard, the curves PNG, the progress bar."""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

from .errors import atomic_output, atomic_write_bytes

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
        with atomic_output(self.path) as handle:
            handle.write(buffer.getvalue())
        if self.writer is not None and history:
            row = history[-1]
            for key, value in row.items():
                if key not in ("epoch", "step") and isinstance(value, (int, float)):
                    self.writer.add_scalar(key, value, row["epoch"])
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def plot_curves(history: list[dict], path: Path) -> None:
    """PNG of train/val loss, the val metric and the learning rate against the epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in history]
    val = [r for r in history if r.get("val_mse_cm") not in (None, "")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(epochs, [r["train_loss"] for r in history], label="train")
    axes[0].plot([r["epoch"] for r in val], [r["val_loss"] for r in val], "o-", label="val")
    axes[0].set(title="loss (weighted CE)", xlabel="epoch", yscale="log")
    axes[0].legend()
    axes[1].plot([r["epoch"] for r in val], [r["val_mse_cm"] for r in val], "o-")
    axes[1].set(title="val error (official metric)", xlabel="epoch", ylabel="cm")
    axes[2].plot(epochs, [r["lr"] for r in history])
    axes[2].set(title="learning rate", xlabel="epoch",
                yscale="log" if all(r["lr"] > 0 for r in history) else "linear")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def progress_bar(enabled: bool, total: int, initial: int):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", desc="train", dynamic_ncols=True)
