"""`kalicalib demo`: renders, registers with the bundled model, writes overlays and a summary."""

import json
from pathlib import Path

import numpy as np
import pytest

from kalicalib.challenge import read_ground_truth_P, read_predictions_P
from kalicalib.cli import main
from kalicalib.metric import per_image_errors_cm

ASSET = Path(__file__).resolve().parents[1] / "kalicalib" / "assets" / "model.pt"


def _check_outputs(out: Path, n: int) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n"] == n and len(summary["status"]) == n
    for k in range(n):
        assert (out / f"frame_{k}.png").is_file() and (out / f"overlay_{k}.png").is_file()
    assert (out / "overview.png").is_file()
    # the summary is the official metric of the written predictions against the cameras
    size, gt = read_ground_truth_P(out / "ground_truth.json")
    errors = per_image_errors_cm(read_predictions_P(out / "predictions.json"), gt, *size)
    assert np.allclose(errors, summary["per_image_cm"]) and summary["mse_cm"] == pytest.approx(errors.mean())
    return summary


def test_demo_with_given_weights(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from kalicalib.network.model import KaliCalibNet, NetConfig
    from kalicalib.network.weights import save_release

    torch.manual_seed(0)
    model = KaliCalibNet(NetConfig(width=8, nonlocal_stages=(4,)))
    weights = tmp_path / "tiny.pt"
    save_release(model, {"net": model.config.as_dict(), "grid": {}, "input_size": [128, 64]},
                 weights, fp16=False)
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "2", "--weights", str(weights),
                 "--courts", "nba"]) == 0
    assert str(out) in capsys.readouterr().out
    summary = _check_outputs(out, 2)
    assert summary["courts"] == ["nba", "nba"] and list(summary["per_court"]) == ["nba"]


def test_bundled_model_is_shipped_and_runs_the_demo(tmp_path, monkeypatch, capsys):
    assert ASSET.is_file(), f"the release model {ASSET} is missing"
    assert ASSET.stat().st_size <= 30e6
    from kalicalib.network.weights import load_checkpoint

    model, meta = load_checkpoint(ASSET)
    assert {"net", "grid", "input_size", "mean_camera"} <= set(meta)
    monkeypatch.chdir(tmp_path)
    assert main(["demo"]) == 0
    assert "kalicalib-demo" in capsys.readouterr().out
    summary = _check_outputs(tmp_path / "kalicalib-demo", 4)
    assert set(summary["status"]) <= {"ok", "fallback"}
    assert summary["courts"] == ["fiba", "nba", "ncaa", "fiba"]  # one frame of each court
    assert summary["per_court"]["fiba"]["n"] == 2
