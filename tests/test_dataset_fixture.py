"""A tiny DeepSportRadar dataset in the exact Kaggle layout, written by the tests themselves.

``write_kaggle_fixture(root)`` writes three arenas (folds A, B, C: one instant each, two
distorted cameras, offsets 0 and 40) with 490×410 images and returns the cameras it wrote,
keyed by view key, so readers can be checked against them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kalicalib.camera import Camera
from kalicalib.files import write_image
from kalicalib.synthetic.blank import render_blank_court
from kalicalib.viz.overlay import draw_court

FIXTURE_SIZE = (490, 410)
FIXTURE_ARENAS = {"KS-FR-CAEN": 24330, "KS-FR-NANTES": 24101, "KS-FR-LEMANS": 23958}
OFFSETS = (0, 40)
KC = np.array([-0.09, 0.015, 0.0004, -0.0003, 0.0])


def fixture_camera(arena_number: int, camera_index: int) -> Camera:
    """A distorted main camera over the near sideline looking at the left or right half."""
    target_x = 800.0 if camera_index == 0 else 2000.0
    camera = Camera.look_at([1400 + 20 * arena_number, 3100, -1000 - 50 * arena_number],
                            [target_x, 700, 0], focal_px=430.0 + 10 * camera_index,
                            image_size=FIXTURE_SIZE, roll_deg=1.0 - camera_index)
    return Camera(camera.K, camera.R, camera.T, KC, FIXTURE_SIZE)


def calibration_json(camera: Camera) -> dict:
    w, h = camera.image_size
    return {"calibration": {
        "KK": camera.K.ravel().tolist(), "R": camera.R.ravel().tolist(),
        "T": camera.T.tolist(), "kc": camera.kc.tolist(), "poscam": camera.C.tolist(),
        "img_width": w, "img_height": h}}


def write_kaggle_fixture(root: Path) -> dict[str, Camera]:
    """Write the fixture under ``root``; returns {view key: camera written}."""
    root = Path(root)
    instants, cameras = [], {}
    for number, (arena, game_id) in enumerate(FIXTURE_ARENAS.items()):
        timestamp = 1513714964263 + 1000 * number
        instants.append({"arena_label": arena, "num_cameras": 2, "game_id": game_id,
                         "league_id": 1, "rule_type": "FIBA", "sport": "basketball",
                         "timestamp": timestamp, "offsets": list(OFFSETS), "format": "png",
                         "annotations": []})
        folder = root / arena / str(game_id)
        folder.mkdir(parents=True, exist_ok=True)
        for c in range(2):
            camera = fixture_camera(number, c)
            (folder / f"camcourt{c + 1}_{timestamp}.json").write_text(
                json.dumps(calibration_json(camera)))
            image = draw_court(render_blank_court(camera, FIXTURE_SIZE), camera)
            for offset in OFFSETS:
                write_image(folder / f"camcourt{c + 1}_{timestamp}_{offset}.png", image)
            cameras[f"{arena}/{game_id}/camcourt{c + 1}_{timestamp}"] = camera
    (root / "basketball-instants-dataset.json").write_text(json.dumps(instants))
    return cameras


def test_fixture_has_the_kaggle_layout(tmp_path):
    cameras = write_kaggle_fixture(tmp_path)
    assert len(cameras) == 6
    assert (tmp_path / "basketball-instants-dataset.json").is_file()
    pngs = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.png"))
    assert len(pngs) == 12
    assert "KS-FR-CAEN/24330/camcourt2_1513714964263_40.png" in pngs
    assert (tmp_path / "KS-FR-CAEN/24330/camcourt1_1513714964263.json").is_file()
