"""The command line: summaries, JSON output, overlay, and one-line errors with exit code 2."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.challenge import camera_to_entry, write_ground_truth, write_predictions
from kalicalib.cli import main

REPO = Path(__file__).resolve().parents[1]
SIZE = (960, 540)


def _cams(n=4):
    return [Camera.look_at([1400, 3000, -1000], [400 + 500 * i, 750, 0], 1200, SIZE) for i in range(n)]


@pytest.fixture
def files(tmp_path):
    cams = _cams()
    gt, pred = tmp_path / "gt.json", tmp_path / "pred.json"
    write_ground_truth(gt, cams)
    write_predictions(pred, [cams[0], None, cams[2], cams[0]])
    return gt, pred


def test_evaluate_json_and_per_image(files, tmp_path, capsys):
    gt, pred = files
    per_image = tmp_path / "per_image.csv"
    assert main(["evaluate", str(pred), str(gt), "--json", "--per-image", str(per_image)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    summary = json.loads(out[0])
    assert set(summary) == {"mse_cm", "median_cm", "under_50", "under_100", "missing", "n"}
    assert summary["n"] == 4 and summary["missing"] == 1
    rows = per_image.read_text().splitlines()
    assert rows[0] == "index,error_cm,missing" and len(rows) == 5
    errors = [float(r.split(",")[1]) for r in rows[1:]]
    assert errors[0] == 0 and errors[2] == 0 and errors[1] > 100 and errors[3] > 100
    assert summary["mse_cm"] == pytest.approx(np.mean(errors))


def test_evaluate_text_summary(files, capsys):
    gt, pred = files
    assert main(["evaluate", str(pred), str(gt)]) == 0
    text = capsys.readouterr().out
    for word in ("mean error", "median", "under 50 cm", "under 100 cm", "missing"):
        assert word in text


def test_short_prediction_list_is_an_error(files, tmp_path, capsys):
    gt, _ = files
    short = tmp_path / "short.json"
    write_predictions(short, _cams(3))
    assert main(["evaluate", str(short), str(gt)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "3 predictions for 4" in err and str(short) in err


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "missing.json", "not found"),
    (lambda d: _write(d / "bad.json", "[{]"), "not valid JSON"),
    (lambda d: _write(d / "bad.json", '[{"P": [1, 2]}]'), "'P' must hold 12"),
])
def test_evaluate_bad_inputs(files, tmp_path, capsys, make, message):
    gt, _ = files
    bad = make(tmp_path)
    assert main(["evaluate", str(bad), str(gt)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(bad) in err and "Traceback" not in err


def _write(path, text):
    path.write_text(text)
    return path


def test_overlay_draws_lines(tmp_path):
    cam = _cams(1)[0]
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), np.zeros((540, 960, 3), np.uint8))
    cam_json = tmp_path / "cam.json"
    cam_json.write_text(json.dumps({"P": camera_to_entry(cam)["P"]}))
    out = tmp_path / "out.png"
    assert main(["overlay", str(image), "--camera", str(cam_json), "--out", str(out)]) == 0
    drawn = cv2.imread(str(out))
    assert drawn.shape == (540, 960, 3) and (drawn.sum(axis=2) > 0).mean() > 0.01
    # a point of the free-throw line lies on a drawn pixel
    (u, v), = cam.court_to_image([[580.0, 750.0]])[0]
    assert 0 < u < 960 and 0 < v < 540
    assert drawn[int(round(v)) - 2:int(round(v)) + 3, int(round(u)) - 2:int(round(u)) + 3].max() > 0


def test_overlay_errors_leave_no_output(tmp_path, capsys):
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG not really")
    cam_json = tmp_path / "cam.json"
    cam_json.write_text(json.dumps({"P": [1.0] * 11}))
    out = tmp_path / "out.png"
    assert main(["overlay", str(corrupt), "--camera", str(cam_json), "--out", str(out)]) == 2
    assert "not a readable image" in capsys.readouterr().err
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.zeros((54, 96, 3), np.uint8))
    assert main(["overlay", str(good), "--camera", str(cam_json), "--out", str(out)]) == 2
    assert "'P' must hold 12" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == [
        "cam.json", "corrupt.png", "good.png"]


def test_debug_shows_the_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "kalicalib.cli", "--debug", "evaluate",
                           str(tmp_path / "a.json"), str(tmp_path / "b.json")],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_every_command_has_help(capsys):
    from kalicalib.cli import build_parser

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    assert {"demo", "evaluate", "overlay"} <= set(commands)
    for name in commands:
        assert main([name, "--help"]) == 0
        assert f"usage: kalicalib {name}" in capsys.readouterr().out


def test_ci_runs_the_readme_test_command():
    readme = (REPO / "README.md").read_text().splitlines()
    commands = [line for line in readme if line.startswith("python3 -m pip install")]
    assert len(commands) >= 2 and "kalicalib demo" in commands[0] and "pytest" in commands[1]
    assert commands[1] in (REPO / ".ci" / "run").read_text()


def test_evaluate_against_another_prediction_of_the_same_frames(files, tmp_path, capsys):
    gt, pred = files
    cams = _cams()
    exact = tmp_path / "exact.json"
    write_predictions(exact, cams)
    assert main(["evaluate", str(pred), str(gt), "--against", str(exact), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    versus = out["against"]
    assert versus["mse_cm"] == 0 and versus["n"] == 4
    # pred is worse on frames 1 and 3, equal on 0 and 2
    assert (versus["better"], versus["worse"]) == (0, 2)
    assert versus["mean_difference_cm"] == pytest.approx(out["mse_cm"])
    low, high = versus["ci95_cm"]
    assert 0 <= low <= versus["mean_difference_cm"] <= high
    assert main(["evaluate", str(pred), str(gt), "--against", str(exact)]) == 0
    text = capsys.readouterr().out
    assert "mean difference" in text and "bootstrap interval" in text and "2 worse" in text
    short = tmp_path / "short.json"
    write_predictions(short, _cams(3))
    assert main(["evaluate", str(pred), str(gt), "--against", str(short)]) == 2
    assert "short.json" in capsys.readouterr().err
