"""Plots written as PNG: training curves, the pose check of the synthetic sampler, the
report of a venue adaptation.

matplotlib's object-oriented API (``Figure``, no pyplot), so plotting never changes the
backend or the figures of the process that imports kalicalib.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..files import atomic_write_bytes


def save_figure(fig: Figure, path, dpi: int = 100) -> None:
    """Lay out ``fig`` and write it to ``path`` as a PNG, atomically."""
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    atomic_write_bytes(path, buffer.getvalue())


def plot_curves(history: list[dict], path: Path) -> None:
    """PNG of train/val loss, the val metric and the learning rate against the epoch."""
    epochs = [r["epoch"] for r in history]
    val = [r for r in history if r.get("val_mse_cm") not in (None, "")]
    fig = Figure(figsize=(13, 3.6))
    axes = fig.subplots(1, 3)
    axes[0].plot(epochs, [r["train_loss"] for r in history], label="train")
    axes[0].plot([r["epoch"] for r in val], [r["val_loss"] for r in val], "o-", label="val")
    axes[0].set(title="loss (weighted CE)", xlabel="epoch", yscale="log")
    axes[0].legend()
    axes[1].plot([r["epoch"] for r in val], [r["val_mse_cm"] for r in val], "o-")
    axes[1].set(title="val error (official metric)", xlabel="epoch", ylabel="cm")
    axes[2].plot(epochs, [r["lr"] for r in history])
    axes[2].set(title="learning rate", xlabel="epoch",
                yscale="log" if all(r["lr"] > 0 for r in history) else "linear")
    save_figure(fig, path)


def plot_pose_check(sampled: dict[str, np.ndarray], real: dict[str, np.ndarray], path) -> None:
    """Histograms of sampled vs real pose statistics side by side, written as a PNG.

    ``sampled`` and ``real`` map each statistic of
    :func:`kalicalib.synthetic.posestats.pose_statistics` to its (N,) values.
    """
    units = {"focal_px": "fx at 960×540 (px)", "tilt_deg": "tilt below horizontal (°)",
             "visible_grid_points": "visible grid points (of 91)",
             "court_share": "court share of the image"}
    fig = Figure(figsize=(16, 3.6))
    names = list(sampled)
    axes = fig.subplots(1, len(names))
    for ax, name in zip(axes, names):
        lo = min(sampled[name].min(), real[name].min())
        hi = max(sampled[name].max(), real[name].max())
        bins = np.linspace(lo, hi, 25)
        ax.hist(real[name], bins, density=True, alpha=0.55, label=f"real (n={len(real[name])})")
        ax.hist(sampled[name], bins, density=True, alpha=0.55,
                label=f"sampler (n={len(sampled[name])})")
        ax.axvline(np.median(real[name]), color="C0", ls="--")
        ax.axvline(np.median(sampled[name]), color="C1", ls="--")
        ax.set_xlabel(units[name])
        ax.set_title(f"median real {np.median(real[name]):.3g} / sampler "
                     f"{np.median(sampled[name]):.3g}", fontsize=9)
    axes[0].legend(fontsize=8)
    save_figure(fig, path, dpi=90)


def plot_adaptation(report: dict, path) -> None:
    """``kalicalib adapt``'s report as a PNG: frames kept per round, the evidence (mean
    confidence and line alignment, on the frames the final check judged) before each round
    and after the last, and the error on
    exactly labelled frames when there were any."""
    rounds = report["rounds"]
    stages = [f"before round {r['round']}" for r in rounds] + ["after"]
    # on the frames the final check judged, so that "after" compares like with like
    evidence = [r.get("evidence_before_checked", r["evidence_before"]) for r in rounds] + [
        report["evidence_after"]]
    labelled = report.get("labelled_error_cm")
    fig = Figure(figsize=(13 if labelled else 9, 3.6))
    axes = fig.subplots(1, 3 if labelled else 2)
    x = np.arange(len(stages))
    judged = [e.get("judged", report["frames"]) for e in evidence]
    axes[0].bar(x, [100 * e["kept"] / n for e, n in zip(evidence, judged)], color="C2")
    for i, (e, n) in enumerate(zip(evidence, judged)):
        axes[0].text(i, 2, f"{e['kept']} of {n}", ha="center", fontsize=8, color="w")
    axes[0].set(title="frames kept as pseudo-labels", ylabel="% of the frames judged",
                xticks=x, ylim=(0, 100))
    axes[0].set_xticklabels(stages, fontsize=8)
    axes[1].plot(x, [e["mean_confidence"] for e in evidence], "o-", label="confidence")
    axes[1].plot(x, [e["mean_alignment"] for e in evidence], "s-", label="line alignment")
    axes[1].set(title=f"evidence, mean over the {report['check_frames']} checked frames",
                xticks=x, ylim=(0, 1))
    axes[1].set_xticklabels(stages, fontsize=8)
    axes[1].legend(fontsize=8)
    if labelled:
        names = ["before", "after"]
        axes[2].bar(names, [labelled[n]["mean_cm"] for n in names], color=["C7", "C0"])
        axes[2].set(title=f"labelled frames (n={labelled['before']['frames']}): mean error",
                    ylabel="cm (official metric)")
    save_figure(fig, path)
