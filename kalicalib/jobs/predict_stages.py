"""The stages of ``kalicalib predict`` for one batch: load, read, finish.

:func:`load_batch` decodes and preprocesses the images, :func:`read_batch` runs the
network on them in one call, :func:`finish_batch` post-processes and writes each item's
outputs. ``predict`` runs them one after another (:func:`run_batch`) or overlapping across
batches (:mod:`.pipeline`); both write the same files. Unreadable images and failing items
become error records; a batch the network fails on is registered image by image.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import KalicalibError
from ..files import read_image, write_image, write_json
from ..viz.overlay import overlay_image


def input_stamp(path: Path) -> list[int] | None:
    """(size, mtime_ns) of an input: an edited file is registered again."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return [stat.st_size, stat.st_mtime_ns]


def beside(base: Path, suffix: str) -> Path:
    """``base`` + suffix (stems may contain dots, so not ``with_suffix``)."""
    return base.parent / (base.name + suffix)


def error_record(path: Path, message: str) -> dict:
    return {"input": str(path), "status": "error", "error": message}


@dataclass
class Batch:
    """One batch on its way through the stages: its inputs, the decoded images, the records
    of the items done so far (errors), the network input and then the network's reading."""

    paths: list[Path]
    stems: list[Path]
    images: dict = field(default_factory=dict)
    records: dict = field(default_factory=dict)
    x: object = None
    preprocess_ms: float = 0.0
    reading: object = None


def load_batch(registrar, paths: list[Path], stems: list[Path]) -> Batch:
    """Decode and preprocess; unreadable images become error records."""
    batch = Batch(paths, stems)
    for j, path in enumerate(paths):
        try:
            batch.images[j] = read_image(path)
        except KalicalibError as exc:
            batch.records[j] = error_record(path, str(exc))
    if batch.images:
        t0 = time.perf_counter()
        try:
            batch.x = registrar.preprocess([batch.images[j] for j in sorted(batch.images)])
        except KalicalibError:  # registered one by one in finish_batch
            batch.x = None
        batch.preprocess_ms = 1e3 * (time.perf_counter() - t0) / len(batch.images)
    return batch


def read_batch(registrar, batch: Batch) -> Batch:
    """The network's reading of the batch in one call (None when it fails: then
    :func:`finish_batch` registers the images one by one)."""
    if batch.x is not None:
        try:
            batch.reading = registrar.read_batch([batch.images[j] for j in sorted(batch.images)],
                                                 batch.x, batch.preprocess_ms)
        except KalicalibError:
            batch.reading = None
        batch.x = None  # the network input is no longer needed
    return batch


def finish_batch(registrar, batch: Batch, overlay: bool, weights_id: str | None
                  ) -> list[dict]:
    """Post-process and write the batch's outputs; failing items become error records."""
    images, records, paths, stems = batch.images, batch.records, batch.paths, batch.stems
    readable = sorted(images)
    results = None
    if batch.reading is not None:
        try:
            results = dict(zip(readable, registrar.register_reading(
                [images[j] for j in readable], batch.reading)))
        except KalicalibError:
            results = None
    if results is None:  # isolate the item that failed
        results = {}
        for j in readable:
            try:
                results[j] = registrar.register(images[j])
            except KalicalibError as exc:
                records[j] = error_record(paths[j], str(exc))
    for j, reg in results.items():
        record = {"input": str(paths[j]), "input_stamp": input_stamp(paths[j]),
                  "weights": weights_id, **reg.to_dict()}
        try:
            if overlay:
                write_image(beside(stems[j], ".png"), overlay_image(images[j], reg))
            write_json(beside(stems[j], ".json"), record)
        except (KalicalibError, OSError) as exc:
            record = error_record(paths[j], f"cannot write outputs ({exc})")
        records[j] = record
    for j in records:
        if records[j].get("status") == "error":
            write_json(beside(stems[j], ".json"), records[j])
    return [records[j] for j in range(len(paths))]


def run_batch(registrar, paths: list[Path], stems: list[Path], overlay: bool,
               weights_id: str | None) -> list[dict]:
    """Register one batch, the stages one after another; unreadable images and failing
    items become error records."""
    batch = read_batch(registrar, load_batch(registrar, paths, stems))
    return finish_batch(registrar, batch, overlay, weights_id)
