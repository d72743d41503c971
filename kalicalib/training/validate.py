"""Validation during training: the loss and the official metric of registered val frames."""

from __future__ import annotations

import sys

import numpy as np
import torch

from ..court import KeypointGrid
from ..errors import KalicalibError
from ..metric import per_image_errors_cm
from ..registration import register_heatmaps
from .env import autocast


@torch.no_grad()
def evaluate(model: torch.nn.Module, loader, criterion, grid: KeypointGrid,
             input_size: tuple[int, int], device, mean_camera=None, dtype=None) -> dict:
    """Validation loss and the official metric (cm) over a loader of clean val items.

    Every image (``input_size`` (W, H), the network input) is registered from its softmax
    heatmaps (:func:`register_heatmaps`; a failed registration falls back to
    ``mean_camera``) and scored against its true ``P``.
    """
    model.eval()
    losses, preds, gts, fallbacks = [], [], [], 0
    for batch in loader:
        x = batch["image"].to(device)
        with autocast(device, dtype):
            logits = model(x)
        losses.append(float(criterion(logits, batch["target"].to(device))) * len(x))
        probs = torch.softmax(logits.float(), dim=1).cpu().numpy()
        for p, P, key in zip(probs, batch["P"].numpy(), batch["key"]):
            try:
                reg = register_heatmaps(p, grid, input_size, fallback_camera=mean_camera)
                preds.append(reg.camera.P)
                fallbacks += reg.status != "ok"
            except KalicalibError as exc:  # scored as the official missing camera
                print(f"kalicalib train: validation {key}: {exc}", file=sys.stderr)
                preds.append(np.full((3, 4), np.nan))
                fallbacks += 1
            gts.append(P)
    if not preds:
        return {}
    errors = per_image_errors_cm(np.stack(preds), np.stack(gts), *input_size)
    return {"val_loss": sum(losses) / len(preds), "val_mse_cm": float(np.mean(errors)),
            "val_median_cm": float(np.median(errors)), "val_fallback": fallbacks / len(preds),
            "val_n": len(preds)}
