"""``kalicalib predict`` / ``export``: batch registration into a folder, ONNX export."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY_INPUT_SIZE, write_tiny_release

from kalicalib.challenge import write_ground_truth
from kalicalib.cli import main
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.files import read_image, write_image
from kalicalib.jobs.predict import (
    collect_inputs,
    predict,
    unique_stems,
    weights_identity,
)
from kalicalib.network.weights import with_meta
from kalicalib.registration import Registrar, RegistrationConfig, mean_camera
from kalicalib.synthetic.blank import broadcast_camera, render_blank_court

FRAME_SIZE = (192, 108)
INPUT_SIZE = TINY_INPUT_SIZE
CORRUPT = (3, 10)


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """A real KaliCalibNet, tiny and untrained, saved as a release file."""
    pytest.importorskip("torch")
    return write_tiny_release(tmp_path_factory.mktemp("weights") / "tiny.pt")


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> Path:
    """12 frames 0.png … 11.png; 3.png holds garbage and 10.png is empty."""
    folder = tmp_path_factory.mktemp("frames")
    camera = broadcast_camera(FRAME_SIZE)
    for i in range(12):
        path = folder / f"{i}.png"
        if i == CORRUPT[0]:
            path.write_bytes(b"definitely not a PNG")
        elif i == CORRUPT[1]:
            path.write_bytes(b"")
        else:
            image = render_blank_court(camera, FRAME_SIZE)
            write_image(path, np.clip(image.astype(int) + 7 * i, 0, 255).astype(np.uint8))
    return folder


def _run(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_predict_folder_with_corrupt_frames_then_evaluate_then_rerun(
        tiny_checkpoint, frames, tmp_path, capsys):
    out = tmp_path / "out"
    rc, stdout, stderr = _run(capsys, "predict", frames, "--weights", tiny_checkpoint,
                              "--out", out, "--overlay", "--batch-size", 5, "--quiet")
    assert rc == 0
    assert "12 images" in stdout and "2 errors" in stdout
    assert "3.png" in stderr and "10.png" in stderr
    entries = json.loads((out / "predictions.json").read_text())
    assert len(entries) == 12
    for i, entry in enumerate(entries):
        record = json.loads((out / f"{i}.json").read_text())
        assert record["input"] == str(frames / f"{i}.png")  # natural order: 10 after 9
        if i in CORRUPT:
            assert entry["status"] == "error" and "P" not in entry
            assert record["status"] == "error" and "image" in record["error"]
            assert not (out / f"{i}.png").exists()
        else:
            assert entry["status"] in ("ok", "fallback") and len(entry["P"]) == 12
            assert record["camera"]["P"] == entry["P"]
            assert (out / f"{i}.png").stat().st_size > 0

    gt = tmp_path / "gt.json"
    write_ground_truth(gt, [mean_camera(FRAME_SIZE)] * 12, size=FRAME_SIZE)
    rc, stdout, _ = _run(capsys, "evaluate", out / "predictions.json", gt, "--json")
    assert rc == 0
    summary = json.loads(stdout)
    assert summary["n"] == 12 and summary["missing"] == 2

    before = (out / "0.json").stat().st_mtime_ns
    rc, stdout, _ = _run(capsys, "predict", frames, "--weights", tiny_checkpoint,
                         "--out", out, "--overlay", "--quiet")
    assert rc == 0 and "10 already done" in stdout and "2 errors" in stdout
    assert (out / "0.json").stat().st_mtime_ns == before
    assert json.loads((out / "predictions.json").read_text()) == entries

    same = tmp_path / "copy.pt"  # the same weights under another name: reused
    same.write_bytes(tiny_checkpoint.read_bytes())
    rc, stdout, _ = _run(capsys, "predict", frames, "--weights", same, "--out", out, "--quiet")
    assert rc == 0 and "10 already done" in stdout

    import torch

    from kalicalib.network.weights import load_checkpoint, save_release

    model, meta = load_checkpoint(tiny_checkpoint)  # other weights at that path: all redone
    with torch.no_grad():
        next(model.parameters()).add_(0.01)
    save_release(model, meta, same)
    rc, stdout, _ = _run(capsys, "predict", frames, "--weights", same, "--out", out, "--quiet")
    assert rc == 0 and "0 already done" in stdout
    assert json.loads((out / "0.json").read_text())["weights"] == weights_identity(same, "argmax, voting, refine, principal point auto, int8")
    assert weights_identity(same, "argmax, voting, refine, principal point auto") != weights_identity(tiny_checkpoint, "argmax, voting, refine, principal point auto")

    image = read_image(frames / "4.png")  # an edited input is registered again
    write_image(frames / "4.png", np.ascontiguousarray(image[:, ::-1]))
    rc, stdout, _ = _run(capsys, "predict", frames, "--weights", same, "--out", out, "--quiet")
    assert rc == 0 and "9 already done" in stdout


class _OracleNetwork:
    """Stand-in network: logits whose softmax is the disk targets of a known camera."""

    def __init__(self, camera):
        self.camera = camera

    def __call__(self, batch):
        target = frame_targets(self.camera, PAPER_GRID, (batch.shape[3], batch.shape[2]))["target"]
        return np.repeat(20.0 * target[None], len(batch), axis=0)


def test_predict_output_scores_under_3_cm_with_exact_heatmaps(tmp_path, capsys):
    size = (480, 272)
    camera = broadcast_camera(size)
    folder = tmp_path / "frames"
    for name in ("b.png", "a.png", "c.jpg"):
        write_image(folder / name, render_blank_court(camera, size))
    # this oracle answers a mirrored image with the same heatmaps: no second opinion
    registrar = Registrar(_OracleNetwork(camera), PAPER_GRID, size,
                          RegistrationConfig(second_opinion_below=0.0))
    summary = predict([str(folder / "*.*")], tmp_path / "out", registrar=registrar,
                      progress=False)
    assert (summary.n, summary.ok, summary.error) == (3, 3, 0)
    inputs = [json.loads((tmp_path / "out" / f"{s}.json").read_text())["input"]
              for s in ("a", "b", "c")]
    assert [Path(p).name for p in inputs] == ["a.png", "b.png", "c.jpg"]
    gt = tmp_path / "gt.json"
    write_ground_truth(gt, [camera] * 3, size=size)
    rc, stdout, _ = _run(capsys, "evaluate", tmp_path / "out" / "predictions.json", gt, "--json")
    assert rc == 0 and json.loads(stdout)["mse_cm"] < 3.0


def test_overlay_marks_a_fallback_with_its_reason():
    from kalicalib.registration import register_heatmaps
    from kalicalib.viz.overlay import REJECTED_BGR, overlay_image

    size = (480, 272)
    camera = broadcast_camera(size)
    image = render_blank_court(camera, size)
    target = frame_targets(camera, PAPER_GRID, size)["target"]
    ok = register_heatmaps(target, PAPER_GRID, size)
    empty = np.zeros_like(target)
    empty[-1] = 1.0  # background everywhere: no keypoint
    failed = register_heatmaps(empty, PAPER_GRID, size)
    assert ok.status == "ok" and failed.status == "fallback"
    band = slice(0, 12)
    drawn = overlay_image(image, failed).astype(int)
    near_orange = np.abs(drawn - REJECTED_BGR).sum(axis=2) < 60
    assert near_orange[band].sum() > 40  # the caption, in the fallback colour
    assert drawn[band].mean() < 0.6 * image[band].mean()  # on a dark band
    plain = overlay_image(image, ok).astype(int)
    assert plain[band].mean() > 0.9 * image[band].mean()  # no caption
    assert (np.abs(plain - REJECTED_BGR).sum(axis=2) < 60).sum() == 0  # nothing orange


def _outputs(folder: Path) -> dict[str, object]:
    """Every file of a predict folder: JSON parsed (timings dropped), other files' bytes."""
    out = {}
    for path in sorted(folder.iterdir()):
        if path.suffix == ".json":
            data = json.loads(path.read_text())
            if isinstance(data, dict):
                data.pop("timings_ms", None)
            out[path.name] = data
        elif not path.name.startswith(".kalicalib"):  # the folder lock
            out[path.name] = path.read_bytes()
    return out


def test_pipelined_predict_writes_the_files_and_order_of_the_sequential_one(
        tiny_checkpoint, frames, tmp_path, capsys):
    """Decoding, the network and the post-processing overlap by default; the outputs are
    exactly those of one stage at a time (12 images, 2 corrupt, batches of 5)."""
    runs = {}
    for name, extra in (("sequential", ["--no-pipeline"]), ("pipelined", [])):
        out = tmp_path / name
        rc, stdout, _ = _run(capsys, "predict", frames, "--weights", tiny_checkpoint, "--out",
                             out, "--overlay", "--batch-size", 5, "--quiet", *extra)
        assert rc == 0 and "12 images" in stdout and "2 errors" in stdout
        runs[name] = _outputs(out)
    assert list(runs["pipelined"]) == list(runs["sequential"])
    assert runs["pipelined"] == runs["sequential"]
    entries = runs["pipelined"]["predictions.json"]
    assert [e["status"] == "error" for e in entries] == [i in CORRUPT for i in range(12)]
    inputs = [runs["pipelined"][f"{i}.json"]["input"] for i in range(12)]
    assert inputs == [str(frames / f"{i}.png") for i in range(12)]


def test_export_onnx_matches_eager_and_predicts_the_same(tiny_checkpoint, frames, tmp_path,
                                                         capsys):
    onnx_path = tmp_path / "tiny.onnx"
    rc, stdout, _ = _run(capsys, "export", "--weights", tiny_checkpoint, "--onnx", onnx_path)
    assert rc == 0 and onnx_path.stat().st_size > 0
    diff = float(re.search(r"max abs diff vs eager: (\S+)", stdout).group(1))
    assert diff < 1e-4
    import onnx

    ops = [node.op_type for node in onnx.load(str(onnx_path)).graph.node]
    assert ops.count("ConvTranspose") == 3  # the stride-1 decoder layer became a Conv

    eager = Registrar.from_checkpoint(tiny_checkpoint, backend="torch")
    onnx = Registrar.from_checkpoint(onnx_path)
    assert onnx.input_size == eager.input_size == tuple(INPUT_SIZE)
    images = [np.random.default_rng(i).integers(0, 256, (108, 192, 3), np.uint8)
              for i in range(3)]
    x = eager.preprocess(images)
    np.testing.assert_allclose(onnx.network(x), eager.network(x), atol=1e-4)

    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "predict", frames / "0.png", frames / "1.png", "--weights",
                    onnx_path, "--backend", "onnx", "--out", out, "--quiet")
    assert rc == 0
    assert len(json.loads((out / "predictions.json").read_text())) == 2


def test_auto_backend_exports_once_into_the_cache_then_reads_it(tiny_checkpoint, tmp_path,
                                                                monkeypatch, capsys):
    pytest.importorskip("onnxruntime")
    from kalicalib.network import export
    from kalicalib.registration import quantize
    from kalicalib.registration.backends import OnnxBackend

    cache = tmp_path / "cache"
    monkeypatch.setenv("KALICALIB_CACHE", str(cache))
    first = Registrar.from_checkpoint(tiny_checkpoint, backend="auto")
    assert isinstance(first.network, OnnxBackend) and first.network.precision == "int8"
    err = capsys.readouterr().err
    assert "exporting tiny.pt to ONNX once" in err and "quantising tiny.pt to int8 once" in err
    (fp32,) = cache.glob("*-opset18.onnx")
    (int8,) = cache.glob("*-opset18-int8.onnx")
    entry = json.loads(int8.with_suffix(".json").read_text())
    assert entry["check"]["accepted"] and entry["onnx_bytes"] == int8.stat().st_size
    stamps = [path.stat().st_mtime_ns for path in (fp32, int8)]

    def no_export(*args, **kwargs):
        raise AssertionError("exported again although the cache holds the file")

    monkeypatch.setattr(export, "export_onnx_bytes", no_export)
    monkeypatch.setattr(quantize, "build_int8", no_export)
    second = Registrar.from_checkpoint(tiny_checkpoint, backend="auto")
    assert isinstance(second.network, OnnxBackend) and second.network.precision == "int8"
    plain = Registrar.from_checkpoint(tiny_checkpoint, backend="auto", precision="fp32")
    assert plain.network.precision == "fp32"
    assert [path.stat().st_mtime_ns for path in (fp32, int8)] == stamps
    assert capsys.readouterr().err == ""
    eager = Registrar.from_checkpoint(tiny_checkpoint, backend="torch")
    x = eager.preprocess([np.random.default_rng(0).integers(0, 256, (108, 192, 3), np.uint8)])
    np.testing.assert_allclose(plain.network(x), eager.network(x), atol=1e-4)
    agree = (second.network(x).argmax(1) == eager.network(x).argmax(1)).mean()
    assert agree >= entry["check"]["limits"]["argmax_agreement"] - 0.05
    assert second.grid == eager.grid and second.input_size == eager.input_size


def test_auto_backend_falls_back_to_torch_and_says_why(tiny_checkpoint, tmp_path, monkeypatch,
                                                       capsys):
    from kalicalib.network import export
    from kalicalib.registration.backends import TorchBackend

    monkeypatch.setenv("KALICALIB_CACHE", str(tmp_path / "cache"))

    def broken_export(*args, **kwargs):
        raise RuntimeError("exporter exploded")

    monkeypatch.setattr(export, "export_onnx_bytes", broken_export)
    registrar = Registrar.from_checkpoint(tiny_checkpoint, backend="auto")
    assert isinstance(registrar.network, TorchBackend)
    err = capsys.readouterr().err
    assert "running tiny.pt with torch" in err and "exporter exploded" in err
    assert not list((tmp_path / "cache").glob("*.onnx"))


def test_bad_inputs_are_one_line_errors(tiny_checkpoint, frames, tmp_path, capsys):
    rc, _, err = _run(capsys, "predict", tmp_path / "nothing*.png", "--weights",
                      tiny_checkpoint, "--out", tmp_path / "o")
    assert rc == 2 and "matches no files" in err and len(err.strip().splitlines()) == 1
    rc, _, err = _run(capsys, "predict", frames, "--weights", tmp_path / "missing.pt",
                      "--out", tmp_path / "o")
    assert rc == 2 and "weights not found" in err
    rc, _, err = _run(capsys, "predict", frames, "--weights", tiny_checkpoint, "--backend",
                      "onnx", "--out", tmp_path / "o")
    assert rc == 2 and "needs an .onnx file" in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    rc, _, err = _run(capsys, "export", "--weights", bad, "--onnx", tmp_path / "x.onnx")
    assert rc == 2 and "bad.pt" in err and not (tmp_path / "x.onnx").exists()
    import torch

    if not torch.cuda.is_available():
        rc, _, err = _run(capsys, "predict", frames, "--weights", tiny_checkpoint, "--device",
                          "cuda", "--out", tmp_path / "o")
        assert rc == 2 and "no CUDA device" in err
    (tmp_path / "empty").mkdir()
    rc, _, err = _run(capsys, "predict", tmp_path / "empty", "--weights", tiny_checkpoint,
                      "--out", tmp_path / "o")
    assert rc == 2 and "holds no images" in err


def test_inputs_expand_in_natural_order_with_unique_stems(tmp_path):
    for name in ("10.png", "2.png", "1.png", "notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "1.png").write_bytes(b"x")
    paths = collect_inputs([str(tmp_path), str(tmp_path / "sub" / "*.png"), "missing.png"])
    assert [p.name for p in paths] == ["1.png", "2.png", "10.png", "1.png", "missing.png"]
    assert unique_stems(paths) == ["1", "2", "10", "1-2", "missing"]


def test_second_opinion_and_tta_flags_reach_the_registration(tiny_checkpoint, frames,
                                                            tmp_path, capsys):
    """The tiny untrained model falls back everywhere: by default each frame gets the
    mirrored second opinion; --no-second-opinion skips it; --tta reads every mirror."""
    runs = {"default": [], "off": ["--no-second-opinion"], "tta": ["--tta"]}
    seen = {}
    for name, flags in runs.items():
        rc, _, _ = _run(capsys, "predict", frames, "--weights", tiny_checkpoint, "--out",
                        tmp_path / name, "--quiet", *flags)
        assert rc == 0
        entry = json.loads(sorted((tmp_path / name).glob("*.json"))[0].read_text())
        assert entry["status"] == "fallback"
        seen[name] = entry
    assert "mirrored image" in seen["default"]["second_opinion"]
    assert seen["off"]["second_opinion"] is None and "second_opinion" not in \
        seen["off"]["timings_ms"]
    assert "mirror" in seen["tta"]["timings_ms"] and "alone" in seen["tta"]["second_opinion"]


def test_the_rescue_flag_reaches_the_registration(tiny_checkpoint, frames, tmp_path, capsys):
    """Weights naming their start (as `kalicalib adapt` writes them): the tiny model falls
    back everywhere, so its start is asked by default and never with --no-rescue; a start
    that has gone is a note, not an error."""
    start = tmp_path / "start.pt"
    shutil.copyfile(tiny_checkpoint, start)
    adapted = with_meta(tiny_checkpoint, tmp_path / "adapted.pt", {"rescue": str(start)})
    seen = {}
    for name, flags in {"default": [], "off": ["--no-rescue"]}.items():
        rc, _, _ = _run(capsys, "predict", frames, "--weights", adapted, "--out",
                        tmp_path / name, "--quiet", *flags)
        assert rc == 0
        seen[name] = json.loads(sorted((tmp_path / name).glob("*.json"))[0].read_text())
    assert "the starting weights" in seen["default"]["rescue"]
    assert seen["off"]["rescue"] is None
    start.unlink()
    rc, _, err = _run(capsys, "predict", frames, "--weights", adapted, "--out",
                      tmp_path / "gone", "--quiet")
    assert rc == 0 and "its fallbacks are not rescued" in err
