"""Whether the int8 model pays on this CPU: both models timed once per CPU, the answer cached.

Static int8 is fast where the CPU multiplies 8-bit integers natively (VNNI: AVX-512 VNNI,
AVX-VNNI, AMX). Where it has AVX2 only, onnxruntime's int8 kernels are about as fast as fp32
(the bundled network on an AVX2-only AMD EPYC: 194 ms int8, 188 ms fp32 a frame), and an
int8 model costs a little accuracy for nothing (onnxruntime's docs advise ``reduce_range``
there against saturation). So ``--backend auto`` without ``--precision`` runs int8 only
where it runs at least :data:`MIN_SPEEDUP` × as fast as fp32 here.

The timing (:func:`measure_ms`: both sessions as the backend builds them, one frame at the
network's input size, a warm-up each and then :data:`ROUNDS` alternating runs, the median)
takes a second or two once; the answer is kept in the cache (:mod:`.onnx_cache`) as
``int8-speed-<cpu>-<model>.json``, keyed by the CPU (its model name and flags,
:func:`cpu_fingerprint`) and the int8 model's SHA-256, so a cache shared by machines of
different CPUs holds one answer for each. ``$KALICALIB_PRECISION`` (``int8`` or ``fp32``)
sets the default without timing, e.g. for a cluster of one CPU kind.
"""

from __future__ import annotations

import hashlib
import os
import platform
import time
from pathlib import Path

import numpy as np

from ..errors import InputError, one_line
from ..files import load_json, write_json
from . import onnx_cache, quantize
from .onnx_cache import say_once

MIN_SPEEDUP = 1.2  # int8 must beat fp32 by this much to be worth its accuracy cost
ROUNDS = 3
PRECISION_ENV = "KALICALIB_PRECISION"
RECORD_FORMAT = "kalicalib-int8-speed-1"


def cpu_fingerprint() -> tuple[str, str]:
    """(the CPU's name, a 16-hex digest of its name and instruction-set flags)."""
    name, flags = "", ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = (part.strip() for part in line.partition(":"))
            if key == "model name" and not name:
                name = value
            elif key == "flags" and not flags:
                flags = " ".join(sorted(value.split()))
    except OSError:  # not Linux: the platform's own description
        pass
    name = name or platform.processor() or platform.machine() or "unknown CPU"
    return name, hashlib.sha256(f"{name}|{flags}".encode()).hexdigest()[:16]


def measure_ms(fp32: bytes, int8: bytes, input_shape: tuple[int, ...]) -> tuple[float, float]:
    """(fp32 ms, int8 ms) of one run of each model on ``input_shape`` (1, 3, H, W), median
    of :data:`ROUNDS` alternating runs after a warm-up each."""
    sessions = [quantize.cpu_session(data) for data in (fp32, int8)]
    x = np.random.default_rng(0).standard_normal(input_shape).astype(np.float32)
    feeds = [{s.get_inputs()[0].name: x} for s in sessions]
    times: list[list[float]] = [[], []]
    for session, feed in zip(sessions, feeds):
        session.run(None, feed)
    for r in range(ROUNDS):
        for k in ((0, 1) if r % 2 == 0 else (1, 0)):
            t0 = time.perf_counter()
            sessions[k].run(None, feeds[k])
            times[k].append(1e3 * (time.perf_counter() - t0))
    return float(np.median(times[0])), float(np.median(times[1]))


def precision_from_env() -> str | None:
    """``$KALICALIB_PRECISION`` (``int8`` or ``fp32``), None when unset."""
    chosen = os.environ.get(PRECISION_ENV, "").strip().lower()
    if chosen and chosen not in ("int8", "fp32"):
        raise InputError(f"${PRECISION_ENV}: must be int8 or fp32, got {chosen!r}")
    return chosen or None


def default_precision(fp32, int8, input_size: tuple[int, int]) -> str:
    """``"int8"`` or ``"fp32"``: the precision ``auto`` runs by default for these two cached
    models (:class:`~.onnx_cache.CachedModel`; ``int8.data`` None when it was refused, then
    ``"int8"``, whose refusal the backend reports). ``input_size`` is (W, H)."""
    if int8.data is None:
        return "int8"
    cpu, key = cpu_fingerprint()
    name = f"int8-speed-{key}-{int8.entry['onnx_sha256'][:16]}.json"
    record = _lookup(name, int8.entry["onnx_sha256"])
    measured = record is None
    if measured:
        try:
            fp32_ms, int8_ms = measure_ms(fp32.data, int8.data, (1, 3, input_size[1],
                                                                  input_size[0]))
        except Exception as exc:  # a timing that fails says nothing against int8
            say_once(f"could not time int8 against fp32 ({one_line(exc)}): int8 is used")
            return "int8"
        record = {"format": RECORD_FORMAT, "cpu": cpu, "int8_sha256": int8.entry["onnx_sha256"],
                  "fp32_ms": fp32_ms, "int8_ms": int8_ms, "speedup": fp32_ms / int8_ms,
                  "min_speedup": MIN_SPEEDUP}
        _store(name, record)
    if record["speedup"] >= MIN_SPEEDUP:
        return "int8"
    if measured:  # said when timed; later runs read the answer from the cache quietly
        say_once(f"fp32, not int8: the int8 model runs {record['speedup']:.2f}× as fast as "
                 f"fp32 on this CPU ({record['cpu']}; int8 needs {MIN_SPEEDUP:g}×), so its "
                 "accuracy cost buys nothing here (--precision int8 runs it anyway)")
    return "fp32"


def _lookup(name: str, int8_sha256: str) -> dict | None:
    for folder in onnx_cache.folders():
        try:
            record = load_json(folder / name)
        except (InputError, OSError):
            continue
        if isinstance(record, dict) and record.get("format") == RECORD_FORMAT and \
                record.get("int8_sha256") == int8_sha256 and \
                isinstance(record.get("speedup"), (int, float)):
            return record
    return _MEMORY.get(name)


_MEMORY: dict[str, dict] = {}  # records of a run whose cache cannot be written


def _store(name: str, record: dict) -> None:
    folder = onnx_cache.writable_cache()
    try:
        if folder is not None:
            write_json(folder / name, record, indent=1)
            return
    except (InputError, OSError):
        pass
    _MEMORY[name] = record  # no cache to keep it in: this process remembers it


__all__ = ["MIN_SPEEDUP", "PRECISION_ENV", "cpu_fingerprint", "measure_ms",
           "precision_from_env", "default_precision"]
