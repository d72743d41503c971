"""What ``kalicalib review`` shows: the frames of a ``video`` or ``predict`` output folder.

A ``video`` folder has ``cameras.jsonl`` (one line per frame) and ``run.json`` (the input
video, the ``--points`` file, the court); its frames are decoded from that video, or, when
it has moved, from ``overlay.mp4`` beside the results (court lines already drawn in). A
``predict`` folder has one ``<stem>.json`` per image, each naming its input image. Nothing
a request names is ever opened: frames are addressed by index only.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..camera import Camera
from ..challenge import camera_from_entry
from ..court import CourtSpec, court_named
from ..errors import InputError, KalicalibError
from ..files import load_json, natural_key, read_image
from ..jobs.video import read_points
from ..registration.refine import LineSearch
from ..video.io import FrameSource

OWN_FILES = {"predictions.json", "summary.json", "run.json", "corrections.json"}
UNSURE_BELOW = 0.5  # confidence under which a frame counts as unsure (timeline, "next unsure")


@dataclass
class FrameRecord:
    """One frame of the folder: index, timing, how it was registered, its camera."""

    frame: int
    time_s: float | None
    shot: int
    cut: bool
    source: str  # keyframe / tracked / fallback / corrected (video); ok / fallback (predict)
    confidence: float
    camera: Camera
    image: str | None = None  # the image file (predict folders)
    alignment: float | None = None  # line alignment of the camera, when known

    def summary(self) -> dict:
        return {"frame": self.frame, "time_s": self.time_s, "shot": self.shot, "cut": self.cut,
                "source": self.source, "confidence": round(float(self.confidence), 4),
                "alignment": None if self.alignment is None else round(self.alignment, 4)}


@dataclass
class ReviewFolder:
    """The frames of one output folder and where their pixels come from."""

    root: Path
    kind: str  # "video" or "predict"
    court: CourtSpec
    frames: list[FrameRecord]
    image_size: tuple[int, int]
    video: Path | None = None  # where video frames are decoded from
    video_note: str | None = None  # why frames come from overlay.mp4, or cannot be shown
    fps: float = 25.0
    points: dict = field(default_factory=dict)  # frame → ((N, 2) px, ids or None)
    _cache: OrderedDict = field(default_factory=OrderedDict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def open(cls, folder) -> "ReviewFolder":
        """Read ``folder``; InputError when it is not a ``video`` or ``predict`` output."""
        root = Path(folder)
        if not root.is_dir():
            raise InputError(f"{str(root)!r}: not a folder")
        root = root.resolve()
        if (root / "cameras.jsonl").is_file():
            return _open_video(root)
        records = _predict_records(root)
        if records:
            return _open_predict(root, records)
        raise InputError(f"{str(root)!r}: holds neither cameras.jsonl (kalicalib video) nor "
                         "per-image results (kalicalib predict)")

    @property
    def by_frame(self) -> dict[int, FrameRecord]:
        return {r.frame: r for r in self.frames}

    @property
    def header(self) -> dict:
        """The ``court`` and ``source`` of this folder's corrections file."""
        source = {"kind": self.kind}
        if self.kind == "video":
            source.update(input=_run_info(self.root).get("input"), fps=self.fps)
        return {"court": self.court.name, "source": source}

    def image(self, frame: int) -> np.ndarray:
        """(H, W, 3) BGR pixels of ``frame``; InputError when they cannot be had."""
        with self._lock:
            if frame in self._cache:
                self._cache.move_to_end(frame)
                return self._cache[frame]
        record = self.by_frame.get(frame)
        if record is None:
            raise InputError(f"frame {frame}: not in this folder")
        if self.kind == "predict":
            image = read_image(record.image)
        else:
            image = self._decode(frame)
        with self._lock:
            self._cache[frame] = image
            while len(self._cache) > 16:
                self._cache.popitem(last=False)
        return image

    def _decode(self, frame: int) -> np.ndarray:
        if self.video is None:
            raise InputError(f"frame {frame}: {self.video_note}")
        for decoded in FrameSource(self.video, fps=self.fps).frames(frame):
            if decoded.index == frame:
                return decoded.image
            if decoded.index > frame:
                break
        raise InputError(f"frame {frame}: not decodable from {str(self.video)!r}")

    def jpeg(self, frame: int, quality: int = 92) -> bytes:
        ok, buffer = cv2.imencode(".jpg", self.image(frame), [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise InputError(f"frame {frame}: cannot be encoded as JPEG")
        return buffer.tobytes()

    def points_cm(self, frame: int, camera: Camera) -> list[dict]:
        """The ``--points`` of ``frame`` on the floor: ``[{"id", "x_cm", "y_cm"}]``."""
        pts, ids = self.points.get(frame, (None, None))
        if pts is None or not len(pts):
            return []
        xy, valid = camera.image_to_floor(pts)
        return [{"id": None if ids is None else int(i), "x_cm": float(x), "y_cm": float(y)}
                for i, (x, y), ok in zip(ids if ids is not None else [None] * len(pts), xy, valid)
                if ok and np.isfinite(x) and np.isfinite(y)]

    def compute_alignments(self, stop: threading.Event | None = None, progress=None) -> None:
        """Fill each video frame's line alignment (one pass over the video, in order)."""
        if self.kind != "video" or self.video is None:
            return
        by_frame = self.by_frame
        try:
            for decoded in FrameSource(self.video, fps=self.fps).frames():
                if stop is not None and stop.is_set():
                    return
                record = by_frame.get(decoded.index)
                if record is None:
                    continue
                H = record.camera.floor_homography
                record.alignment = LineSearch(decoded.image, self.court).score(H / H[2, 2])[0]
                if progress is not None:
                    progress(1)
        except KalicalibError:
            return  # the timeline shows what was measured


def _run_info(root: Path) -> dict:
    path = root / "run.json"
    if not path.is_file():
        return {}
    data = load_json(path, "run file")
    return data if isinstance(data, dict) else {}


def _open_video(root: Path) -> ReviewFolder:
    run = _run_info(root)
    court = court_named(str(run.get("court") or "fiba"))
    frames: list[FrameRecord] = []
    with open(root / "cameras.jsonl") as handle:
        for n, line in enumerate(handle, 1):
            try:
                r = json.loads(line)
                camera = camera_from_entry(r["camera"], f"cameras.jsonl line {n}")
                frames.append(FrameRecord(int(r["frame"]), float(r["time_s"]), int(r["shot"]),
                                          bool(r["cut"]), str(r["source"]),
                                          float(r["confidence"]), camera))
            except (ValueError, KeyError, TypeError, KalicalibError):
                break  # a torn last line of a killed run
    if not frames:
        raise InputError(f"{str(root / 'cameras.jsonl')!r}: holds no frames")
    size = frames[0].camera.image_size
    video, note = None, None
    source = Path(run["input"]) if isinstance(run.get("input"), str) else None
    if source is not None and source.exists():
        video = source
    elif (root / "overlay.mp4").is_file():
        video, note = root / "overlay.mp4", (f"the input {str(source)!r} is gone: frames "
                                             "come from overlay.mp4 (court lines drawn in)")
    else:
        note = f"the input {str(source)!r} is gone and there is no overlay.mp4"
    fps = 25.0
    if video is not None and video.is_file():
        fps = FrameSource(video).fps
    points = {}
    if isinstance(run.get("points"), str) and Path(run["points"]).is_file():
        points = read_points(run["points"])
    return ReviewFolder(root, "video", court, frames, tuple(size), video, note, fps, points)


def _predict_records(root: Path) -> list[tuple[Path, dict]]:
    out = []
    for path in sorted(root.glob("*.json"), key=natural_key):
        if path.name in OWN_FILES:
            continue
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(record, dict) and isinstance(record.get("input"), str) \
                and record.get("status") in ("ok", "fallback") \
                and isinstance(record.get("camera"), dict):
            out.append((path, record))
    return out


def _open_predict(root: Path, records) -> ReviewFolder:
    frames = []
    courts = {r.get("court", "fiba") for _, r in records}
    if len(courts) > 1:
        raise InputError(f"{str(root)!r}: registrations of several courts ({sorted(courts)})")
    for i, (path, r) in enumerate(records):
        size = tuple(r.get("image_size") or (960, 540))
        camera = camera_from_entry(r["camera"], str(path), size)
        alignment = r.get("line_alignment")
        frames.append(FrameRecord(i, None, 0, False, r["status"], float(r.get("confidence", 0)),
                                  camera, r["input"],
                                  float(alignment) if isinstance(alignment, (int, float))
                                  else None))
    sizes = {f.camera.image_size for f in frames}
    return ReviewFolder(root, "predict", court_named(courts.pop()), frames,
                        tuple(max(sizes)), None, None)
