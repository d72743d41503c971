"""The Kaggle-layout reader, the official split and ``kalicalib dataset info``."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from helpers import FIXTURE_SIZE, write_kaggle_fixture

from kalicalib.cli import main
from kalicalib.datasets.base import FrameSource
from kalicalib.datasets.dsr import (
    DeepSportDataset,
    arena_fold,
    list_views,
    read_calibration,
    scan,
)
from kalicalib.errors import InputError
from kalicalib.files import read_image


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    root = tmp_path_factory.mktemp("kaggle")
    return root, write_kaggle_fixture(root)


@pytest.fixture()
def dsr(pristine, tmp_path):
    """A fresh copy of the fixture dataset (tests may break its files)."""
    root = tmp_path / "dataset"
    shutil.copytree(pristine[0], root)
    return root, pristine[1]


def test_reads_back_identical_calibrations(dsr):
    root, written = dsr
    data = DeepSportDataset(root, split="all")
    assert isinstance(data, FrameSource)
    assert len(data) == len(written) == 6
    for i in range(len(data)):
        frame = data[i]
        expected = written[frame.key]
        for name in ("K", "R", "T", "kc"):
            np.testing.assert_array_equal(getattr(frame.camera, name), getattr(expected, name))
        assert frame.camera.image_size == FIXTURE_SIZE
        assert frame.image.shape == (FIXTURE_SIZE[1], FIXTURE_SIZE[0], 3)
        np.testing.assert_array_equal(frame.image, read_image(data.views[i].image_path))
        assert data.views[i].offset == 0
        assert frame.camera.has_distortion


def test_official_split_by_arena(dsr):
    root, _ = dsr
    arenas = {split: {v.arena for v in list_views(root, split)}
              for split in ("train", "val", "test", "all")}
    assert arenas["test"] == {"KS-FR-CAEN"}
    assert arenas["val"] == {"KS-FR-NANTES"}
    assert arenas["train"] == {"KS-FR-LEMANS"}
    assert len(arenas["all"]) == 3
    assert arena_fold("KS-FR-VICHY") == "E" and arena_fold("KS-XX-NOWHERE") is None
    with pytest.raises(InputError, match="split"):
        DeepSportDataset(root, split="training")


def test_offset_selects_the_image(dsr):
    root, _ = dsr
    views = list_views(root, "all", offset=40)
    assert all(v.image_path.name.endswith("_40.png") for v in views)
    with pytest.raises(InputError, match="offset 7"):
        list_views(root, "all", offset=7)


def test_missing_and_corrupt_files_name_the_file(dsr, tmp_path_factory):
    root, _ = dsr
    empty = tmp_path_factory.mktemp("empty")
    with pytest.raises(InputError, match="basketball-instants-dataset.json"):
        DeepSportDataset(empty)
    data = DeepSportDataset(root, split="all")
    data.views[0].image_path.unlink()
    with pytest.raises(InputError, match=data.views[0].image_path.name):
        data[0]
    data.views[1].image_path.write_bytes(b"not a png")
    with pytest.raises(InputError, match="not a readable image"):
        data[1]
    calib = data.views[2].calibration_path
    calib.write_text(json.dumps({"calibration": {"R": [1, 0, 0]}}))
    with pytest.raises(InputError, match=f"{calib.name}.*KK"):
        read_calibration(calib)
    calib.write_text("{not json")
    with pytest.raises(InputError, match=f"{calib.name}': not valid JSON"):
        data[2]
    (root / "basketball-instants-dataset.json").write_text('{"a": 1}')
    with pytest.raises(InputError, match="expected a JSON list"):
        DeepSportDataset(root)


def test_scan_collects_problems_and_goes_on(dsr):
    root, _ = dsr
    views = list_views(root, "all")
    views[0].image_path.unlink()
    views[3].calibration_path.write_text("[]")
    instants_path = root / "basketball-instants-dataset.json"
    instants = json.loads(instants_path.read_text())
    instants.append({"arena_label": "KS-XX-NOWHERE", "game_id": 1, "timestamp": 5,
                     "num_cameras": 1, "offsets": [0]})
    instants.append({"game_id": 1})
    instants_path.write_text(json.dumps(instants))
    report = scan(root, progress=False)
    text = "\n".join(report.problems)
    assert report.instants == 5
    assert views[0].image_path.name in text and "image not found" in text
    assert views[3].calibration_path.name in text
    assert "KS-XX-NOWHERE: arena not in the official folds" in text
    assert "[4]: missing key 'arena_label'" in text
    assert report.views_per_split() == {"train": 2, "val": 2, "test": 2, "all": 7}
    # the camera of the missing image is fine, so four of the seven views have a size
    assert sum(report.image_sizes.values()) == 4


def test_dataset_info_cli(dsr, capsys):
    root, _ = dsr
    assert main(["dataset", "info", str(root)]) == 0
    out = capsys.readouterr().out
    assert "KS-FR-CAEN" in out and "fold A" in out
    assert "490x410 (6)" in out and "problems       0" in out
    assert main(["dataset", "info", str(root), "--json", "--decode"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["views_per_split"]["all"] == 6 and info["image_sizes"] == {"490x410": 6}
    assert main(["dataset", "info", str(root / "nowhere")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nowhere': dataset folder not found" in err


def test_image_size_mismatch_is_reported(dsr):
    root, _ = dsr
    data = DeepSportDataset(root, split="test")
    path = data.views[0].calibration_path
    calib = json.loads(path.read_text())
    calib["calibration"]["img_width"] = 2456
    path.write_text(json.dumps(calib))
    with pytest.raises(InputError, match="490x410 but its calibration says 2456x410"):
        data[0]
    assert any("2456x410" in p for p in scan(root, progress=False).problems)


def test_dataset_sample_cli_writes_a_figure(dsr, tmp_path_factory, capsys):
    root, _ = dsr
    out = tmp_path_factory.mktemp("fig") / "sample.png"
    assert main(["dataset", "sample", str(root), "--split", "val", "--out", str(out),
                 "--no-augment"]) == 0
    figure = read_image(out)
    assert figure.shape[1] == 2 * 960 and figure.shape[0] > 540
    assert figure[:540, 960:].max() > 0  # the label map has disks
    assert main(["dataset", "sample", str(root), "--index", "9", "--out", str(out)]) == 2
    assert "--index: 9 is outside the 2 views" in capsys.readouterr().err
