"""A batch from start to end: skip what is finished, run the rest on an engine, summarise.

    DIR/<item>/              each item's outputs, those of ``kalicalib video`` or ``predict``
    DIR/summary.csv, .json   one row per item (:data:`~.worker.ROW_FIELDS`), rewritten
                             atomically each time an item finishes
    DIR/.stamps/<item>.json  a finished item's identity and row: a rerun skips the item
                             when its input, weights and settings are unchanged

The engines are interchangeable: the same items give the same files on either.
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

from tqdm import tqdm

from ..errors import InputError
from ..files import (file_sha256, folder_lock, load_json, remove_stale_temporaries, write_json,
                     write_text)
from ..network.meta import weights_path
from .items import BatchItem
from .worker import ROW_FIELDS, WorkerConfig

STAMPS = ".stamps"


def run_batch(items: list[BatchItem], config: WorkerConfig, engine, progress: bool = True
              ) -> list[dict]:
    """Run ``items`` on ``engine`` (:class:`~.local.LocalEngine` or
    :class:`~.ray_engine.RayEngine`) into ``config.out_dir``; returns the rows in item
    order (``status``: ``done``, ``skipped`` — finished by an earlier run —, or ``error``)."""
    out = Path(config.out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{str(out)!r}: exists and is not a folder")
    digests: dict = {}
    identities = [item.identity(_weights_id(item.weights, digests), config.options(item.kind))
                  for item in items]
    with folder_lock(out, "kalicalib batch"):
        remove_stale_temporaries(out)  # of summary writes a killed run left
        rows: list[dict] = []
        for item, identity in zip(items, identities):
            rows.append(_finished(out, item, identity) or _pending(item))
        todo = [i for i, row in enumerate(rows) if row["status"] == "pending"]
        write_summary(out, rows)
        counter = _FrameCounter(out, [items[i] for i in todo])
        bar = tqdm(total=len(items), initial=len(items) - len(todo), unit="item",
                   desc=f"batch ({engine.name})", disable=not progress, dynamic_ncols=True)
        try:
            for result in engine.map([items[i] for i in todo], config):
                if result is not None:
                    k, row = result
                    index = todo[k]
                    rows[index] = {f: row.get(f) for f in ROW_FIELDS}
                    if row["status"] == "done":
                        write_json(out / STAMPS / f"{items[index].name}.json",
                                   {"identity": identities[index], "row": rows[index]})
                    write_summary(out, rows)
                    counter.finished(k, row)
                    bar.update(1)
                bar.set_postfix_str(f"{counter.rate():.1f} frames/s", refresh=True)
        finally:
            bar.close()
    return rows


class _FrameCounter:
    """Frames registered by this run, overall: the lines running videos have added to their
    ``cameras.jsonl`` (read as they grow, on a file system the workers share), and the images
    of finished stills items."""

    def __init__(self, out: Path, items: list[BatchItem]):
        self.t0 = time.perf_counter()
        self.files = [out / item.name / "cameras.jsonl" if item.kind == "video" else None
                      for item in items]
        self.offsets = [_size(f) if f else 0 for f in self.files]  # what was there before
        self.lines = [0] * len(items)
        self.stills = 0

    def finished(self, k: int, row: dict) -> None:
        if self.files[k] is None:
            self.stills += row.get("frames_this_run") or 0
        else:
            self._read(k)
            self.files[k] = None  # done: its count stays
            self.lines[k] = max(self.lines[k], row.get("frames_this_run") or 0)

    def rate(self) -> float:
        for k, path in enumerate(self.files):
            if path is not None:
                self._read(k)
        elapsed = time.perf_counter() - self.t0
        return (sum(self.lines) + self.stills) / elapsed if elapsed > 0 else 0.0

    def _read(self, k: int) -> None:
        path = self.files[k]
        size = _size(path)
        if size < self.offsets[k]:  # a resumed try truncated what a killed one left
            self.offsets[k] = size
        if size > self.offsets[k]:
            with open(path, "rb") as handle:
                handle.seek(self.offsets[k])
                self.lines[k] += handle.read(size - self.offsets[k]).count(b"\n")
            self.offsets[k] = size


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _weights_id(weights: str | None, digests: dict) -> str:
    """The weights by content (first 16 hex of their SHA-256), hashed once per file."""
    path = weights_path(weights)
    if path not in digests:
        digests[path] = "sha256:" + file_sha256(path, "weights")[:16]
    return digests[path]


def _finished(out: Path, item: BatchItem, identity: dict) -> dict | None:
    """The stamped row of an item an earlier run finished with these settings."""
    stamp = out / STAMPS / f"{item.name}.json"
    if not stamp.is_file() or not (out / item.name / "predictions.json").is_file():
        return None
    try:
        saved = load_json(stamp, "stamp")
    except InputError:
        return None
    if not isinstance(saved, dict) or saved.get("identity") != identity:
        return None
    return {**saved["row"], "status": "skipped"}


def _pending(item: BatchItem) -> dict:
    return {**{f: None for f in ROW_FIELDS}, "item": item.name, "input": item.path,
            "kind": item.kind, "status": "pending", "error": ""}


def write_summary(out: Path, rows: list[dict]) -> None:
    """``summary.json`` (a list of rows) and ``summary.csv``, each written atomically."""
    write_json(out / "summary.json", rows, indent=1)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=ROW_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({f: ("" if row.get(f) is None else row[f]) for f in ROW_FIELDS}
                     for row in rows)
    write_text(out / "summary.csv", text.getvalue())


def totals(rows: list[dict]) -> dict:
    """Counts by status and the frames of the finished items."""
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "error")}
    return {**counts, "frames": sum(r["frames"] or 0 for r in rows
                                    if r["status"] in ("done", "skipped"))}
