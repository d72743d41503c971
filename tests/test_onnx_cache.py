"""The ONNX cache and the int8 default: checked exports, refused quantisations, bad files."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from helpers import write_tiny_release

from kalicalib.cli import main
from kalicalib.files import write_image
from kalicalib.registration import Registrar
from kalicalib.synthetic.blank import broadcast_camera, render_blank_court

pytest.importorskip("onnxruntime")
FRAME_SIZE = (192, 108)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return write_tiny_release(tmp_path_factory.mktemp("weights") / "tiny.pt")


@pytest.fixture(scope="module")
def filled_cache(tiny, tmp_path_factory) -> Path:
    """A cache holding the tiny checkpoint's fp32 export and its accepted int8 model."""
    cache = tmp_path_factory.mktemp("cache")
    previous = os.environ.get("KALICALIB_CACHE")
    os.environ["KALICALIB_CACHE"] = str(cache)
    try:
        registrar = Registrar.from_checkpoint(tiny, backend="auto")
    finally:
        os.environ["KALICALIB_CACHE"] = previous or ""
    assert registrar.network.precision == "int8"
    return cache


@pytest.fixture
def cache(filled_cache, tmp_path, monkeypatch) -> Path:
    """A copy of :func:`filled_cache` of this test's own."""
    folder = tmp_path / "cache"
    shutil.copytree(filled_cache, folder)
    monkeypatch.setenv("KALICALIB_CACHE", str(folder))
    return folder


@pytest.fixture(scope="module")
def frame_png(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("frame") / "frame.png"
    write_image(path, render_blank_court(broadcast_camera(FRAME_SIZE), FRAME_SIZE))
    return path


def _inputs(registrar) -> np.ndarray:
    rng = np.random.default_rng(0)
    return registrar.preprocess([rng.integers(0, 256, (108, 192, 3), np.uint8)
                                 for _ in range(2)])


def _files(cache: Path) -> tuple[Path, Path]:
    (fp32,) = cache.glob("*-opset18.onnx")
    return fp32, fp32.with_name(fp32.name.replace(".onnx", "-int8.onnx"))


def _entry(model: Path) -> dict:
    return json.loads(model.with_suffix(".json").read_text())


def _matches_entry(model: Path) -> bool:
    entry = _entry(model)
    data = model.read_bytes()
    return len(data) == entry["onnx_bytes"] and hashlib.sha256(data).hexdigest() == entry[
        "onnx_sha256"]


def _flip_weights(model: Path) -> None:
    """Overwrite part of the largest initializer in place: the file still parses and runs."""
    import onnx

    data = bytearray(model.read_bytes())
    proto = onnx.load_from_string(bytes(data))
    raw = max((t.raw_data for t in proto.graph.initializer), key=len)
    at = bytes(data).find(raw)
    assert at > 0 and len(raw) >= 256
    data[at:at + 256] = bytes(range(256))
    model.write_bytes(bytes(data))
    onnx.load_from_string(bytes(data))  # still a valid model


def test_a_broken_quantisation_is_refused_with_its_reason_and_fp32_runs(
        tiny, cache, monkeypatch, capsys):
    """Calibrated on blank frames, the int8 model's logits drift far from fp32's (its
    argmax agreement alone would pass): refused, the reason said, fp32 run, the refusal
    recorded so that the next run neither quantises again nor runs int8."""
    from kalicalib.registration import quantize

    fp32, int8 = _files(cache)
    int8.unlink()
    int8.with_suffix(".json").unlink()
    good = quantize.calibration_batches

    def blank(meta, *args, **kwargs):
        return [np.zeros_like(batch) for batch in good(meta, *args, **kwargs)]

    monkeypatch.setattr(quantize, "calibration_batches", blank)
    registrar = Registrar.from_checkpoint(tiny, backend="auto")
    err = capsys.readouterr().err
    assert registrar.network.precision == "fp32"
    assert "running tiny.pt in fp32, not int8" in err and "logit error" in err
    entry = json.loads(int8.with_suffix(".json").read_text())
    assert entry["refused"] and not entry["check"]["accepted"] and not int8.exists()
    assert entry["check"]["argmax_agreement"] >= entry["check"]["limits"]["argmax_agreement"]
    eager = Registrar.from_checkpoint(tiny, backend="torch")
    x = _inputs(eager)
    np.testing.assert_allclose(registrar.network(x), eager.network(x), atol=1e-4)

    def no_quantisation(*args, **kwargs):
        raise AssertionError("quantised again although the refusal is recorded")

    monkeypatch.setattr(quantize, "build_int8", no_quantisation)
    from kalicalib.registration import onnx_cache

    onnx_cache._SAID.clear()
    again = Registrar.from_checkpoint(tiny, backend="auto")
    assert again.network.precision == "fp32"
    assert capsys.readouterr().err.count("logit error") == 1


def test_a_forced_tolerance_refuses_the_int8_model(tiny, cache, monkeypatch, capsys):
    """The registration figures are part of the check: a tolerance no model meets refuses."""
    from kalicalib.registration import quantize

    _, int8 = _files(cache)
    int8.unlink()
    monkeypatch.setattr(quantize, "TOLERANCES", quantize.Int8Tolerances(
        median_factor=0.5, median_slack_cm=-1.0))
    registrar = Registrar.from_checkpoint(tiny, backend="auto")
    assert registrar.network.precision == "fp32"
    assert "median registration error" in capsys.readouterr().err


def test_a_cached_int8_model_not_matching_its_checksum_is_rebuilt_not_run(
        tiny, cache, monkeypatch, capsys):
    fp32, int8 = _files(cache)
    genuine = Registrar.from_checkpoint(tiny, backend="auto")
    x = _inputs(genuine)
    expected = genuine.network(x)
    shutil.copyfile(fp32, int8)  # another valid model in its place
    calls = []
    from kalicalib.registration import quantize

    real = quantize.build_int8
    monkeypatch.setattr(quantize, "build_int8", lambda *a: calls.append(1) or real(*a))
    capsys.readouterr()
    rebuilt = Registrar.from_checkpoint(tiny, backend="auto")
    err = capsys.readouterr().err
    assert calls == [1] and "does not match the SHA-256" in err and int8.name in err
    assert rebuilt.network.precision == "int8" and _matches_entry(int8)
    np.testing.assert_allclose(rebuilt.network(x), expected, atol=1e-5)


def test_a_bit_flipped_or_replaced_cached_export_is_made_again(tiny, cache, capsys):
    """Issue 43 item 2: the cache entry records the export's own SHA-256, checked before
    use; a cached file that still parses but is not the one exported is made again, never
    run."""
    fp32, int8 = _files(cache)
    clean = {p: Registrar.from_checkpoint(tiny, backend="auto", precision=p)
             for p in ("int8", "fp32")}
    x = _inputs(clean["fp32"])
    expected = {p: r.network(x) for p, r in clean.items()}
    for model in (fp32, int8):
        _flip_weights(model)
    capsys.readouterr()
    for precision in ("fp32", "int8"):
        again = Registrar.from_checkpoint(tiny, backend="auto", precision=precision)
        assert again.network.precision == precision
        np.testing.assert_allclose(again.network(x), expected[precision], atol=1e-5)
    assert "does not match the SHA-256" in capsys.readouterr().err
    assert _matches_entry(fp32) and _matches_entry(int8)


def test_a_truncated_or_empty_cached_export_is_repaired(tiny, cache, capsys):
    """Issue 43 item 17: a truncated or empty cached .onnx is made again (not a fall back
    to torch on every run)."""
    from kalicalib.registration.backends import OnnxBackend

    fp32, int8 = _files(cache)
    fp32.write_bytes(fp32.read_bytes()[: fp32.stat().st_size // 2])
    int8.write_bytes(b"")
    registrar = Registrar.from_checkpoint(tiny, backend="auto")
    assert isinstance(registrar.network, OnnxBackend) and registrar.network.precision == "int8"
    assert "running tiny.pt with torch" not in capsys.readouterr().err
    assert _matches_entry(fp32) and _matches_entry(int8)


def test_an_unwritable_cache_is_said_once_and_exports_go_elsewhere(tiny, tmp_path,
                                                                   monkeypatch, capsys):
    """Issue 43 item 17: when the cache cannot be written, the user is told once and the
    exports go to a private temporary folder, reused by the next run (no torch fall back,
    no export on every run)."""
    import tempfile

    from kalicalib.network import export
    from kalicalib.registration import onnx_cache
    from kalicalib.registration.backends import OnnxBackend

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("KALICALIB_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    registrar = Registrar.from_checkpoint(tiny, backend="auto")
    err = capsys.readouterr().err
    assert isinstance(registrar.network, OnnxBackend) and registrar.network.precision == "int8"
    assert err.count("cannot be written") == 1 and "running tiny.pt with torch" not in err
    kept = tmp_path / "tmp" / f"kalicalib-cache-{os.getuid()}"
    assert len(list(kept.glob("*.onnx"))) == 2

    def no_export(*args, **kwargs):
        raise AssertionError("exported again")

    monkeypatch.setattr(export, "export_onnx_bytes", no_export)
    onnx_cache._SAID.clear()
    again = Registrar.from_checkpoint(tiny, backend="auto")
    assert isinstance(again.network, OnnxBackend) and again.network.precision == "int8"


@contextmanager
def _deadline(seconds: int):
    def expired(signum, frame):
        raise TimeoutError(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _one_line(capsys, code, *names) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "Traceback" not in err, err
    for name in names:
        assert name in err, (name, err)
    return err


def test_weights_that_are_not_a_regular_file_of_plausible_size_are_refused_at_once(
        tmp_path, frame_png, capsys):
    """Issue 43 item 6: --weights /dev/zero, a FIFO or a huge sparse file is refused from
    its metadata, in one line, before anything reads it (it used to hang or take 31 s)."""
    fifo = tmp_path / "weights.fifo"
    os.mkfifo(fifo)
    sparse = tmp_path / "huge.pt"
    with open(sparse, "wb") as handle:
        handle.truncate(12 << 30)
    cases = {"/dev/zero": "a device", str(fifo): "a FIFO", str(sparse): "not a plausible"}
    for weights, why in cases.items():
        for command in (["predict", str(frame_png), "--out", str(tmp_path / "o")],
                        ["video", str(frame_png.parent), "--out", str(tmp_path / "v")]):
            with _deadline(10):
                code = main([*command, "--weights", weights, "--quiet"])
            _one_line(capsys, code, repr(weights), why)


def _onnx_with_meta(filled_cache: Path, out: Path, meta_text: str) -> Path:
    import onnx

    (fp32,) = filled_cache.glob("*-opset18.onnx")
    proto = onnx.load(str(fp32))
    for prop in proto.metadata_props:
        if prop.key == "kalicalib_meta":
            prop.value = meta_text(prop.value) if callable(meta_text) else meta_text
    out.write_bytes(proto.SerializeToString())
    return out


def test_an_onnx_file_with_unusable_meta_is_a_one_line_error(filled_cache, tmp_path,
                                                             frame_png, capsys):
    """Issue 43 item 12: kalicalib_meta that is not JSON, or an input_size of [0, 0], is a
    one-line error naming the file (it was a JSONDecodeError / cv2.error traceback)."""
    not_json = _onnx_with_meta(filled_cache, tmp_path / "not-json.onnx", "{not json")

    def zero_size(text):
        return json.dumps({**json.loads(text), "input_size": [0, 0]})

    zero = _onnx_with_meta(filled_cache, tmp_path / "zero.onnx", zero_size)
    for model, why in ((not_json, "is not JSON"), (zero, "input_size")):
        code = main(["predict", str(frame_png), "--weights", str(model), "--out",
                     str(tmp_path / model.stem), "--quiet"])
        _one_line(capsys, code, repr(str(model)), why)
        assert not (tmp_path / model.stem / "predictions.json").exists()
