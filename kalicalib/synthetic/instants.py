"""Writing synthetic frames in the Kaggle "basketball-instants-dataset" layout.

    <root>/basketball-instants-dataset.json
    <root>/<arena_label>/<game_id>/camcourt<c+1>_<timestamp>_<offset>.png   raw image
    <root>/<arena_label>/<game_id>/camcourt<c+1>_<timestamp>.json           calibration

Instant ``j`` holds the two cameras of frames ``2j`` and ``2j + 1``. With sampled poses the
images are the full raw frames (e.g. 2456×2054) with the raw calibration, lens distortion
included (``kc``); pool poses have no raw frame, so their view camera is written as is.
Arena labels are ``SYNTH-ARENA-<k>``: clearly synthetic, outside the official folds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..camera import Camera
from ..errors import KalicalibError
from ..files import write_image, write_json
from .render import SyntheticRenderer
from .scene import Ball

INSTANTS_FILE = "basketball-instants-dataset.json"
FIRST_TIMESTAMP_MS = 1_600_000_000_000


def calibration_entry(camera: Camera) -> dict:
    """The ``"calibration"`` object of a camcourt JSON (flat lists, cm, pixels)."""
    w, h = camera.image_size
    return {"KK": [float(v) for v in camera.K.ravel()], "R": [float(v) for v in camera.R.ravel()],
            "T": [float(v) for v in camera.T], "kc": [float(v) for v in camera.kc],
            "poscam": [float(v) for v in camera.C], "img_width": int(w), "img_height": int(h)}


def _player_annotations(renderer: SyntheticRenderer, instant: int, epoch: int) -> list[dict]:
    """Head, hips and feet of the instant's players (figures are drawn facing each camera,
    so the feet are given along court x)."""
    arena = renderer.arena(renderer.arena_key(instant, epoch))
    out = []
    for p in renderer.players(arena, instant, epoch):
        if isinstance(p, Ball):
            out.append({"type": "ball", "center": [float(v) for v in p.centre_cm]})
            continue
        s = p.height_cm / 200.0
        x, y = (float(v) for v in p.foot_cm)
        out.append({"type": "player", "head": [x, y, -173 * s], "hips": [x, y, -100 * s],
                    "foot1": [x - p.stride_cm / 2, y, 0.0], "foot2": [x + p.stride_cm / 2, y, 0.0]})
    return out


def _render_instant(renderer: SyntheticRenderer, j: int, epoch: int) -> list[tuple]:
    """(raw camera, image) of both cameras of instant ``j``."""
    out = []
    for c in range(2):
        index = 2 * j + c
        view = renderer.view(index, epoch)
        raw = view.raw if view.raw is not None else view.camera
        out.append((raw, renderer.render_camera(raw, index, epoch, stream="photo-raw").image))
    return out


def write_instants(root: str | Path, renderer: SyntheticRenderer, n_frames: int,
                   epoch: int = 0, progress: bool = True,
                   failures: list[dict] | None = None) -> list[dict]:
    """Write the instants of frames ``0 … n_frames - 1``; returns the instants list.

    An instant that cannot be rendered is left out (both cameras) and, when ``failures`` is
    given, recorded there as ``{"instant": j, "error": ...}``; otherwise it raises.
    """
    root = Path(root)
    instants = []
    for j in tqdm(range((n_frames + 1) // 2), desc="instants", unit="instant",
                  disable=not progress):
        try:
            cameras = _render_instant(renderer, j, epoch)
        except KalicalibError as exc:
            if failures is None:
                raise
            failures.append({"instant": j, "error": str(exc)})
            continue
        key = renderer.arena_key(j, epoch)
        arena_label = f"SYNTH-ARENA-{key[0]:02d}{key[1]:04d}"
        game_id = str(renderer.seed)
        timestamp = FIRST_TIMESTAMP_MS + 2000 * j
        folder = root / arena_label / game_id
        for c, (raw, image) in enumerate(cameras):
            write_image(folder / f"camcourt{c + 1}_{timestamp}_0.png", image)
            write_json(folder / f"camcourt{c + 1}_{timestamp}.json",
                       {"calibration": calibration_entry(raw)})
        instants.append({"arena_label": arena_label, "num_cameras": 2, "game_id": game_id,
                         "league_id": "SYNTHETIC", "rule_type": renderer.court.name.upper(),
                         "sport": "basketball",
                         "timestamp": timestamp, "offsets": [0], "format": "png",
                         "annotations": _player_annotations(renderer, j, epoch)})
    write_json(root / INSTANTS_FILE, instants)
    return instants


def crop_entry(view) -> list[float] | None:
    """The raw → view pixel map of a view as a flat (9) list, or None."""
    return None if view.crop is None else [float(v) for v in np.ravel(view.crop)]
