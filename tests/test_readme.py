"""The README's Python examples and shell commands run as written and compute what they say.

The first two commands (install + ``kalicalib demo``, install + the test suite) are the
exceptions: CI runs the second (tests/test_cli.py checks that), and ``kalicalib demo`` runs in
tests/test_demo.py."""

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
COMMANDS = [line for block in re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
            for line in block.strip().splitlines() if not line.startswith("python3 -m pip")]


def _check_geometry(ns):
    """The homography of projected grid points gives back the camera's floor mapping."""
    H_true = ns["camera"].floor_homography
    H_rec = ns["recovered"].floor_homography
    np.testing.assert_allclose(H_rec / H_rec[2, 2], H_true / H_true[2, 2], rtol=1e-6, atol=1e-9)
    assert ns["valid"].all()
    expected, _ = ns["camera"].image_to_floor([[480.0, 400.0]])
    np.testing.assert_allclose(ns["feet_cm"], expected, atol=1e-3)


def _check_registrar(ns):
    """The bundled model registers the synthetic frame; units and directions agree."""
    reg = ns["reg"]
    assert reg.status in ("ok", "fallback") and 0.0 <= reg.confidence <= 1.0
    assert ns["feet_m"].shape == (2, 2) and np.isfinite(ns["feet_m"]).all()
    np.testing.assert_allclose(ns["feet_m"] * 100, reg.image_to_court(
        [[612.0, 431.0], [250.5, 388.0]]), rtol=1e-9)
    assert ns["ball_px"].shape == (1, 2)
    assert ns["camera"].P.shape == (3, 4) and ns["camera"].image_size == (960, 540)
    back = reg.court_to_image(ns["feet_m"], unit="m")
    np.testing.assert_allclose(back, [[612.0, 431.0], [250.5, 388.0]], atol=1e-6)


def _check_training_item(ns):
    """A training item at the paper's input size with heatmap targets of its keypoints."""
    item = ns["item"]
    assert tuple(item["image"].shape) == (3, 540, 960)
    assert tuple(item["target"].shape) == (94, 135, 240)
    assert 10 <= int(item["visible"].sum()) <= 93


def _check_camera_3d(ns):
    """Rays, planes and the ball agree with each other and with the camera."""
    reg = ns["reg3d"]
    assert {"focal_px", "principal_point_px", "camera_centre_cm", "k1"} <= set(
        reg.camera_provenance)
    np.testing.assert_allclose(ns["centre_cm"], reg.camera.C)
    np.testing.assert_allclose(np.linalg.norm(ns["directions"], axis=1), 1.0)
    np.testing.assert_allclose(ns["heads_m"][:, 2], -1.9)
    back = reg.court_to_image(ns["heads_m"], unit="m")
    np.testing.assert_allclose(back, [[612.0, 380.0]], atol=1e-4)
    ball = ns["ball_cm"]  # on the ray through its centre pixel
    along = (ball - ns["centre_cm"]) / np.linalg.norm(ball - ns["centre_cm"])
    np.testing.assert_allclose(along, ns["directions"][0], atol=1e-9)


def _check_video(ns):
    """One registration per frame, in order, most of them tracked between keyframes."""
    reg, video = ns["reg"], ns["video"]
    assert reg.frame == 39 and reg.shot >= 0 and reg.source in ("keyframe", "tracked", "fallback")
    assert video.stats["keyframes"] < 20 and ns["feet_m"].shape == (1, 2)


CHECKS = {"recovered": _check_geometry, "video": _check_video, "reg": _check_registrar, "item": _check_training_item,
          "reg3d": _check_camera_3d}


def _check_for(code):
    names = [name for name in CHECKS if re.search(rf"^{name} = ", code, flags=re.M)]
    assert len(names) == 1, "each README example needs exactly one check in tests/test_readme.py"
    return CHECKS[names[0]]


def test_every_check_has_its_example():
    assert sorted(_check_for(code).__name__ for code in BLOCKS) == sorted(
        f.__name__ for f in CHECKS.values())


def _user_inputs(tmp_path: Path, code: str) -> None:
    """The files the examples read from a user: a synthetic frame, a short broadcast clip."""
    if "frame.png" in code:
        from kalicalib.files import write_image
        from kalicalib.synthetic import SyntheticFrames

        write_image(tmp_path / "frame.png", SyntheticFrames(1, seed=5)[0].image)
    if "game.mp4" in code:
        from kalicalib.synthetic.sequence import SequenceConfig, write_sequence
        write_sequence(tmp_path / "seq", 7, SequenceConfig(n_frames=40, n_shots=2,
                                                           min_shot_frames=15, players=4),
                       progress=False)
        (tmp_path / "seq" / "sequence.mp4").rename(tmp_path / "game.mp4")


def test_readme_shell_commands_run(tmp_path):
    """Every README command after the first two, in order, in one folder: exit 0, and each
    output folder holds what the README says it writes."""
    assert COMMANDS and all(c.startswith("kalicalib ") for c in COMMANDS), COMMANDS
    _user_inputs(tmp_path, "\n".join(COMMANDS))
    outs = []
    for line in COMMANDS:
        args = shlex.split(line, comments=True)
        proc = subprocess.run([sys.executable, "-m", "kalicalib.cli", *args[1:], *(
            ["--quiet"] if args[1] in ("render", "predict", "video") else [])],
            cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{line}\n{proc.stderr[-2000:]}"
        if "--out" in args:
            outs.append((args[1], tmp_path / args[args.index("--out") + 1]))
    for command, out in outs:
        wrote = {p.name for p in out.iterdir()}
        expected = {"render": {"images", "ground_truth.json"},
                    "predict": {"predictions.json"},
                    "video": {"cameras.jsonl", "predictions.json", "summary.json"}}[command]
        assert expected <= wrote, (command, sorted(wrote))
        if command == "video" and "--overlay" in COMMANDS[-1]:
            assert "overlay.mp4" in wrote
        if command == "predict":
            entries = json.loads((out / "predictions.json").read_text())
            assert len(entries) >= 1


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _user_inputs(tmp_path, code)
    namespace = {}
    exec(compile(code, str(README), "exec"), namespace)
    _check_for(code)(namespace)
