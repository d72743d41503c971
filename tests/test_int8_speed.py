"""``--backend auto``'s default precision: int8 only where it is faster than fp32 on this CPU."""

from __future__ import annotations

import json
import shutil

import pytest
from helpers import write_tiny_release

from kalicalib.errors import InputError
from kalicalib.registration import Registrar, backends, int8_speed

pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_release(tmp_path_factory.mktemp("weights") / "tiny.pt")


@pytest.fixture(scope="module")
def filled_cache(tiny, tmp_path_factory):
    """A cache holding the tiny checkpoint's fp32 export and int8 model (made once)."""
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("KALICALIB_CACHE", str(cache))
        backends.cached_model(tiny, "int8")
    return cache


@pytest.fixture
def timed(monkeypatch, tmp_path, filled_cache):
    """A copy of :func:`filled_cache`, no precision from the environment, and a stand-in
    timer whose (fp32 ms, int8 ms) the test sets; ``calls`` counts the timings."""
    shutil.copytree(filled_cache, tmp_path / "cache")
    monkeypatch.setenv("KALICALIB_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(int8_speed.PRECISION_ENV, raising=False)
    monkeypatch.setattr(backends, "_AUTO_PRECISION", {})
    monkeypatch.setattr(int8_speed, "_MEMORY", {})
    state = {"ms": (100.0, 50.0), "calls": 0}

    def measure(fp32, int8, shape):
        state["calls"] += 1
        assert shape[:2] == (1, 3) and fp32 != int8  # one frame, the two models
        return state["ms"]
    monkeypatch.setattr(int8_speed, "measure_ms", measure)
    return state


def test_int8_where_it_is_faster_and_fp32_where_it_is_not(tiny, timed, monkeypatch, capsys):
    assert Registrar.from_checkpoint(tiny, backend="auto").network.precision == "int8"
    tmp = backends.cache_dir()
    (record_path,) = tmp.glob("int8-speed-*.json")
    record = json.loads(record_path.read_text())
    assert record["speedup"] == 2.0 and record["cpu"] == int8_speed.cpu_fingerprint()[0]

    # another CPU (other flags): timed again, its own record; int8 is no faster there
    monkeypatch.setattr(int8_speed, "cpu_fingerprint", lambda: ("AVX2-only CPU", "f" * 16))
    monkeypatch.setattr(backends, "_AUTO_PRECISION", {})
    timed["ms"] = (100.0, 95.0)
    slow = Registrar.from_checkpoint(tiny, backend="auto")
    assert slow.network.precision == "fp32" and timed["calls"] == 2
    assert "1.05× as fast as fp32 on this CPU (AVX2-only CPU" in capsys.readouterr().err
    assert len(list(tmp.glob("int8-speed-*.json"))) == 2
    # asked for, int8 runs anyway; and the record is reused, not timed again (nor said)
    assert Registrar.from_checkpoint(tiny, backend="auto",
                                     precision="int8").network.precision == "int8"
    monkeypatch.setattr(backends, "_AUTO_PRECISION", {})
    monkeypatch.setattr(int8_speed.onnx_cache, "_SAID", set())
    assert Registrar.from_checkpoint(tiny, backend="auto").network.precision == "fp32"
    assert timed["calls"] == 2 and "as fast as fp32" not in capsys.readouterr().err


def test_a_record_of_another_int8_model_is_not_used(tiny, timed, monkeypatch):
    Registrar.from_checkpoint(tiny, backend="auto")
    (record_path,) = backends.cache_dir().glob("int8-speed-*.json")
    record = json.loads(record_path.read_text())
    record_path.write_text(json.dumps({**record, "int8_sha256": "0" * 64, "speedup": 0.5}))
    monkeypatch.setattr(backends, "_AUTO_PRECISION", {})
    assert Registrar.from_checkpoint(tiny, backend="auto").network.precision == "int8"
    assert timed["calls"] == 2


def test_the_environment_sets_the_default_without_timing(tiny, timed, monkeypatch):
    monkeypatch.setenv(int8_speed.PRECISION_ENV, "fp32")
    assert Registrar.from_checkpoint(tiny, backend="auto").network.precision == "fp32"
    assert timed["calls"] == 0
    monkeypatch.setenv(int8_speed.PRECISION_ENV, "int4")
    with pytest.raises(InputError, match=r"\$KALICALIB_PRECISION: must be int8 or fp32"):
        Registrar.from_checkpoint(tiny, backend="auto")


def test_a_refused_int8_model_is_not_timed(tiny, timed, monkeypatch):
    refused = int8_speed.default_precision(object(), type("M", (), {"data": None})(), (64, 36))
    assert refused == "int8" and timed["calls"] == 0  # the backend reports the refusal


def test_the_timer_runs_both_models(tiny, monkeypatch, filled_cache):
    monkeypatch.setenv("KALICALIB_CACHE", str(filled_cache))
    fp32, int8 = backends.cached_model(tiny), backends.cached_model(tiny, "int8")
    w, h = json.loads(backends._onnx_meta(fp32.data))["input_size"]
    fp32_ms, int8_ms = int8_speed.measure_ms(fp32.data, int8.data, (1, 3, h, w))
    assert fp32_ms > 0 and int8_ms > 0
