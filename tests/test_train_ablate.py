"""``kalicalib ablate`` on a micro config: six rows, one tiny epoch each, the paper's table."""

import pytest
import yaml
from helpers import BlankCourtFrames

from kalicalib.errors import InputError
from kalicalib.training.ablate import (
    default_configs,
    load_rows,
    markdown_table,
    run_ablation,
)

MICRO = {"seed": 7, "input_size": [64, 48], "net": {"width": 8, "pretrained": None},
         "targets": {"radius_hm": 1.0}, "augment": {"color_jitter": True},
         "optim": {"batch_size": 2, "epochs": 1, "lr": 1e-3},
         "run": {"val_every": 1, "num_workers": 0, "mean_camera_samples": 2,
                 "tensorboard": False}}


def test_default_rows_follow_the_papers_table():
    rows = load_rows(default_configs())
    flags = {r.name: r.flags() for r in rows}
    assert rows[0].name == "paper" and flags["paper"] == (True, True, True, True)
    assert flags["no_color_jitter"] == (False, True, True, True)
    assert flags["no_flip"] == (True, False, True, True)
    assert flags["uniform_grid"] == (True, True, False, True)
    assert flags["no_rims"] == (True, True, True, False)
    assert rows[-1].name == "nie_et_al" and rows[-1].config.ablation_label


def test_micro_ablation_writes_the_table(tmp_path):
    base = tmp_path / "micro.yaml"
    base.write_text(yaml.safe_dump(MICRO))
    rows = load_rows(default_configs(), base)
    assert all(r.config.input_size == (64, 48) and r.config.seed == 7 for r in rows)
    assert rows[3].config.grid.sampling == "uniform"  # the delta survives the base

    seen_seeds = []

    def sources(cfg):
        seen_seeds.append(cfg.seed)
        return BlankCourtFrames(2, (64, 48), seed=1), BlankCourtFrames(2, (64, 48), seed=2)

    table = run_ablation(rows, tmp_path / "abl", sources, "micro val", progress=False)
    text = table.read_text()
    body = [line for line in text.splitlines() if line.startswith("| x") or line.startswith("|  ")]
    assert len(body) == 5, text
    assert body[0].startswith("| x | x | x | x | ") and body[1].startswith("|   | x | x | x | ")
    assert "| Nie et al. - keypoints only | | | |" in text
    baseline = [line for line in text.splitlines() if line.startswith("| Challenge baseline")]
    assert len(baseline) == 1 and float(baseline[0].split("|")[-2]) > 0
    assert all(r.error == "" and r.mse_cm > 0 for r in rows), [r.error for r in rows]
    assert f"{rows[0].mse_cm:.2f}" in body[0]
    assert seen_seeds == [7] * 7  # six runs, then the baseline row's val frames
    assert (tmp_path / "abl" / "no_rims" / "model.pt").is_file()
    assert all(r.best_epoch == 1 and 0 <= r.fallback <= 1 for r in rows)
    assert "| 6 | nie_et_al | 1 | 64×48 | 1 |" in text


def test_failed_rows_are_recorded_and_the_rest_run(tmp_path):
    base = tmp_path / "micro.yaml"
    base.write_text(yaml.safe_dump(MICRO))
    rows = load_rows(default_configs()[:2], base)

    def sources(cfg):
        if cfg.name == "paper":
            raise InputError("frames.json: broken")
        return BlankCourtFrames(2, (64, 48), seed=1), BlankCourtFrames(2, (64, 48), seed=2)

    text = run_ablation(rows, tmp_path / "abl", sources, progress=False).read_text()
    assert "failed: frames.json: broken" in text
    assert rows[1].mse_cm > 0


def test_rows_must_share_a_seed(tmp_path):
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text(yaml.safe_dump({**MICRO, "name": "a"}))
    b.write_text(yaml.safe_dump({**MICRO, "name": "b", "seed": 8}))
    with pytest.raises(InputError, match="share one seed"):
        load_rows([a, b])
    assert "pending" in markdown_table(load_rows([a]), "x")


def test_baseline_row_reproduces_the_challenge_figure_on_real_val_poses(dsr_val_path):
    import numpy as np

    from kalicalib.challenge import read_ground_truth
    from kalicalib.datasets.base import Frame
    from kalicalib.registration import mean_camera
    from kalicalib.training.config import config_from_dict
    from kalicalib.training.data import constant_camera_error_cm

    _, cameras = read_ground_truth(dsr_val_path)

    class Poses:  # blank 960×540 frames with the real val cameras
        def __len__(self):
            return len(cameras)

        def set_epoch(self, epoch):
            pass

        def __getitem__(self, i):
            return Frame(np.zeros((540, 960, 3), np.uint8), cameras[i], f"val/{i}")

    cfg = config_from_dict({"input_size": [960, 540]})
    error = constant_camera_error_cm(cfg, Poses(), mean_camera((960, 540)))
    assert abs(error - 489.13) < 0.01, error  # shared/README: the baseline on dsr_val.json
