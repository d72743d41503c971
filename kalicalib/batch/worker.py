"""One batch worker: the network loaded once, each item run as its single command runs it.

A video item is :func:`kalicalib.jobs.video.video` into ``DIR/<name>/``, a stills item
:func:`kalicalib.jobs.predict.predict`, both with the worker's loaded registrar, so an item's
files are those the command writes (``summary.json``'s timings aside). A failure of the
item's input (or any other exception) becomes the item's error row; the worker goes on.
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2

from ..errors import KalicalibError, one_line
from ..jobs.predict import collect_inputs, predict, unique_stems
from ..jobs.predict import load_registrar as predict_registrar
from ..jobs.video import video
from ..video.registrar import VideoRegistrar
from .items import BatchItem

try:
    import resource
except ImportError:  # Windows: no peak memory in the summary
    resource = None

ROW_FIELDS = ("item", "input", "kind", "status", "frames", "seconds", "frames_per_s",
              "mean_confidence", "fallbacks", "cuts", "attempts", "worker_peak_rss_mb", "error")


def load_registrar(kind: str, weights: str | None, device: str):
    """The registrar the single command loads: ``video``'s keyframe registrar (onnxruntime
    on a cached export on CPU) or ``predict``'s."""
    if kind == "video":
        return VideoRegistrar.load_registrar(weights, device)
    return predict_registrar(weights, device)


@dataclass(frozen=True)
class WorkerConfig:
    """What every item of a batch shares. ``mode``, ``keyframe_every``, ``keyframe_voting``,
    ``overlay`` and ``fps`` (of folders of frames) are ``kalicalib video``'s options;
    ``loader(kind, weights, device)`` loads a registrar (default :func:`load_registrar`)."""

    out_dir: str
    device: str = "cpu"
    mode: str = "offline"
    keyframe_every: int = 25
    keyframe_voting: str = "unfollowed"
    overlay: bool = False
    fps: float = 25.0
    loader: Callable | None = None

    def options(self, kind: str) -> dict:
        """The settings a finished item's stamp records."""
        if kind != "video":
            return {"overlay": self.overlay}
        return {"mode": self.mode, "keyframe_every": self.keyframe_every,
                "keyframe_voting": self.keyframe_voting, "overlay": self.overlay,
                "fps": self.fps}


@dataclass
class ItemWorker:
    """Runs items one after another; registrars are kept per (kind, weights)."""

    config: WorkerConfig
    cache_size: int = 2
    _registrars: dict = field(default_factory=dict)

    def registrar(self, kind: str, weights: str | None):
        key = (kind, weights)
        if key not in self._registrars:
            if len(self._registrars) >= self.cache_size:
                self._registrars.pop(next(iter(self._registrars)))
            load = self.config.loader or load_registrar
            self._registrars[key] = load(kind, weights, self.config.device)
        return self._registrars[key]

    def run(self, item: BatchItem) -> dict:
        """The item's summary row (:data:`ROW_FIELDS` but ``attempts``), ``frames_this_run``
        added; never raises for a bad item."""
        out = Path(self.config.out_dir) / item.name
        t0 = time.perf_counter()
        try:
            registrar = self.registrar(item.kind, item.weights)
            t0 = time.perf_counter()  # the item's time, not the network's loading
            if item.kind == "video":
                row = self._video(item, out, registrar)
            else:
                row = self._stills(item, out, registrar)
        except KalicalibError as exc:
            row = {"status": "error", "error": str(exc)}
        except Exception as exc:  # a defect on one item must not stop the batch
            print(f"kalicalib batch: {item.path!r}:\n{traceback.format_exc()}", file=sys.stderr)
            row = {"status": "error", "error": f"{type(exc).__name__}: {one_line(exc)}"}
        seconds = time.perf_counter() - t0
        done = row.get("frames_this_run", 0)
        return {"item": item.name, "input": item.path, "kind": item.kind, "frames": None,
                "mean_confidence": None, "fallbacks": None, "cuts": None, "error": "",
                "frames_this_run": 0, **row, "seconds": round(seconds, 3),
                "frames_per_s": round(done / seconds, 2) if done and seconds > 0 else None,
                "worker_peak_rss_mb": _peak_rss_mb()}

    def _video(self, item: BatchItem, out: Path, registrar) -> dict:
        c = self.config
        # tracking's RANSAC draws from OpenCV's process-wide generator: start each item from
        # the state a fresh `kalicalib video` process starts from (seed 0 is that state)
        cv2.setRNGSeed(0)
        summary = video(item.path, out, weights=item.weights, mode=c.mode,
                        start_s=item.start_s, end_s=item.end_s, overlay=c.overlay,
                        points_path=item.points, court=item.court,
                        keyframe_every=c.keyframe_every, fps=c.fps, progress=False,
                        keyframe_voting=c.keyframe_voting,
                        registrar=registrar)
        records = [json.loads(line) for line in open(out / "cameras.jsonl")]
        return {"status": "done", "frames": summary["frames"],
                "frames_this_run": summary["frames_this_run"],
                "mean_confidence": _mean([r["confidence"] for r in records]),
                "fallbacks": summary["sources"]["fallback"], "cuts": summary["cuts"],
                "error": "; ".join(f"frame {u['frame']}: {u['error']}"
                                   for u in summary["unreadable_frames"])}

    def _stills(self, item: BatchItem, out: Path, registrar) -> dict:
        summary = predict([item.path], out, weights=item.weights, overlay=self.config.overlay,
                          device=self.config.device, court=item.court, progress=False,
                          loaded=registrar)
        stems = unique_stems(collect_inputs([item.path]))
        confidences = []
        for stem in stems:
            record = json.loads((out / f"{stem}.json").read_text())
            if record.get("status") in ("ok", "fallback"):
                confidences.append(record["confidence"])
        registered = summary.ok + summary.fallback
        return {"status": "done" if registered else "error", "frames": summary.n,
                "frames_this_run": summary.n - summary.skipped,
                "mean_confidence": _mean(confidences), "fallbacks": summary.fallback,
                "cuts": None, "error": "; ".join(summary.errors)}


def _peak_rss_mb() -> float | None:
    """The worker process's peak resident memory so far (Linux and macOS)."""
    if resource is None:  # Windows
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (2**20 if sys.platform == "darwin" else 2**10), 1)


def _mean(values) -> float | None:
    return round(sum(values) / len(values), 4) if values else None
