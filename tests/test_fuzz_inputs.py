"""Random bytes and random JSON into every command that reads a file: never a traceback,
exit 2 (or a per-item error), and no partial output."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from helpers import write_tiny_release

from kalicalib.camera import Camera
from kalicalib.challenge import camera_to_entry, write_ground_truth, write_predictions
from kalicalib.cli import main
from kalicalib.files import write_image
from kalicalib.synthetic.blank import broadcast_camera, render_blank_court

CAMERA = Camera.look_at([1400, 3000, -1000], [900, 750, 0], 1200, (960, 540))
NUMBERS = st.one_of(st.integers(-10 ** 6, 10 ** 6), st.floats(allow_nan=True, allow_infinity=True))
JSON = st.recursive(st.none() | st.booleans() | NUMBERS | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=13)
                    | st.dictionaries(st.sampled_from(["P", "K", "R", "T", "kc", "width",
                                                       "height", "x"]), inner, max_size=6),
                    max_leaves=40)


@st.composite
def mutated_challenge_file(draw) -> bytes:
    """A valid ground-truth file (size header + two views) with one value replaced."""
    data = [{"width": 960, "height": 540}] + [camera_to_entry(CAMERA)] * 2
    i = draw(st.integers(0, len(data) - 1))
    data[i] = dict(data[i])
    key = draw(st.sampled_from(sorted(data[i]) + ["P"]))
    if draw(st.booleans()):
        data[i].pop(key, None)
    else:
        data[i][key] = draw(JSON | NUMBERS | st.lists(NUMBERS, min_size=11, max_size=13))
    return json.dumps(data).encode()


CONTENT = st.one_of(st.binary(max_size=300),
                    JSON.map(lambda v: json.dumps(v).encode()),
                    st.lists(JSON, min_size=1, max_size=4).map(lambda v: json.dumps(v).encode()),
                    mutated_challenge_file())
FUZZ = settings(max_examples=25, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def world():
    """A scratch folder with a valid ground truth, predictions, frame and tiny weights."""
    root = Path(tempfile.mkdtemp(prefix="kalicalib-fuzz-"))
    write_ground_truth(root / "gt.json", [CAMERA, CAMERA])
    write_predictions(root / "pred.json", [CAMERA, CAMERA])
    write_image(root / "frame.png", render_blank_court(broadcast_camera((192, 108)), (192, 108)))
    write_tiny_release(root / "tiny.pt")
    yield root
    shutil.rmtree(root, ignore_errors=True)


def _run(capsys, argv) -> tuple[int, str]:
    code = main(argv)  # an exception here (a traceback for the user) fails the test
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def _clean_error(code, err):
    assert code == 2, err
    assert err.strip().count("\n") == 0 and err.startswith("kalicalib: error:"), err


def _fuzz_one(world, capsys, content: bytes, name: str, argv, output: Path):
    """Run a command on a fuzzed ``name``; on failure: a clean error and no ``output``."""
    (world / name).write_bytes(content)
    if output.is_dir():
        shutil.rmtree(output)
    output.unlink(missing_ok=True)
    code, err = _run(capsys, argv)
    if code != 0:
        _clean_error(code, err)
        assert not (output / "ground_truth.json" if output.suffix == "" else output).exists()


@FUZZ
@given(content=CONTENT, as_ground_truth=st.booleans())
def test_evaluate_survives_any_file(world, capsys, content, as_ground_truth):
    bad = str(world / "bad.json")
    files = [str(world / "pred.json"), bad] if as_ground_truth else [bad, str(world / "gt.json")]
    out = world / "per_image.csv"
    _fuzz_one(world, capsys, content, "bad.json",
              ["evaluate", *files, "--per-image", str(out)], out)


@FUZZ
@given(content=CONTENT)
def test_overlay_survives_any_camera_file(world, capsys, content):
    out = world / "overlay.png"
    _fuzz_one(world, capsys, content, "camera.json",
              ["overlay", str(world / "frame.png"), "--camera", str(world / "camera.json"),
               "--out", str(out)], out)


@FUZZ
@given(content=CONTENT)
def test_render_survives_any_pose_file(world, capsys, content):
    out = world / "render"
    _fuzz_one(world, capsys, content, "poses.json",
              ["render", "--poses", str(world / "poses.json"), "--out", str(out), "--quiet",
               "--size", "96x54"], out)


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(content=st.binary(max_size=400), suffix=st.sampled_from([".png", ".jpg", ".bmp"]))
def test_predict_survives_any_image_file(world, capsys, content, suffix):
    bad = world / f"input{suffix}"
    bad.write_bytes(content)
    out = world / "predict"
    shutil.rmtree(out, ignore_errors=True)
    code, _ = _run(capsys, ["predict", str(bad), "--weights", str(world / "tiny.pt"), "--out",
                            str(out), "--quiet"])
    entries = json.loads((out / "predictions.json").read_text())
    assert len(entries) == 1
    assert code == (0 if entries[0]["status"] in ("ok", "fallback") else 2)
    assert not list(out.glob(".*.tmp"))
