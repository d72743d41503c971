"""``corrections.json``: the frames a person corrected in ``kalicalib review``.

::

    {"format": "kalicalib-corrections", "version": 1, "court": "fiba",
     "source": {"kind": "video", "input": "/abs/game.mp4", "fps": 25.0},   # or "predict"
     "corrections": [{"frame": 12, "time_s": 0.48, "image": null,           # predict: its file
                      "image_size": [960, 540], "landmarks": ["left far corner", …],
                      "court_points_cm": [[x, y], …], "image_points_px": [[u, v], …],
                      "camera": {challenge entry}, "homography_court_to_image": [[…]],
                      "line_alignment": 0.81, "saved_at": "2026-12-22T05:00:00Z"}, …]}

One entry per frame, in frame order. Every save takes a lock (``fcntl.flock`` on
``.corrections.lock`` beside it, and a thread lock), reads the file again, replaces or adds
its frame's entry and writes the whole file atomically: two browser tabs (or two servers)
saving at once lose nothing. :func:`read_corrections` checks a file with one-line errors
naming it; ``kalicalib video --corrections`` takes its cameras as anchors of their shots,
``kalicalib adapt --labels`` its frames as exact labels (:func:`labelled_frames`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..camera import Camera
from ..challenge import camera_from_entry
from ..errors import InputError, as_array
from ..files import load_json, write_image, write_json
from ..video.io import FrameSource

FORMAT = "kalicalib-corrections"
VERSION = 1
FILE_NAME = "corrections.json"
_LOCK_NAME = ".corrections.lock"
_THREAD_LOCK = threading.Lock()


@dataclass
class Correction:
    """One corrected frame: its index, camera and the points it was fitted to."""

    frame: int
    camera: Camera
    court_points_cm: np.ndarray  # (N, 2)
    image_points_px: np.ndarray  # (N, 2)
    image: str | None = None  # the image file (predict folders); None: a frame of the video
    time_s: float | None = None

    @property
    def homography_court_to_image(self) -> np.ndarray:
        H = self.camera.floor_homography
        return H / H[2, 2]


@dataclass
class Corrections:
    """A parsed ``corrections.json``: its header (court, source) and entries by frame."""

    path: Path
    court: str
    source: dict
    entries: dict[int, Correction]


def is_corrections_file(data) -> bool:
    return isinstance(data, dict) and data.get("format") == FORMAT


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    with _THREAD_LOCK:
        fd = os.open(folder / _LOCK_NAME, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # releases the flock


def _current(path: Path, header: dict) -> dict:
    data = load_json(path, "corrections file") if path.exists() else None
    if data is None:
        return {"format": FORMAT, "version": VERSION, **header, "corrections": []}
    if not is_corrections_file(data) or not isinstance(data.get("corrections"), list):
        raise InputError(f"{path}: not a kalicalib corrections file; move it away to save "
                         "corrections here")
    return data


def save_correction(folder, header: dict, entry: dict) -> list[dict]:
    """Add or replace ``entry`` (its ``"frame"``) in ``folder/corrections.json``; returns
    the file's entries after the save. ``header``: ``court`` and ``source``."""
    folder = Path(folder)
    path = folder / FILE_NAME
    with _locked(folder):
        data = _current(path, header)
        entry = {**entry, "saved_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        kept = [e for e in data["corrections"] if e.get("frame") != entry["frame"]]
        data["corrections"] = sorted(kept + [entry], key=lambda e: e["frame"])
        write_json(path, data, indent=1)
        return data["corrections"]


def delete_correction(folder, frame: int) -> bool:
    """Remove ``frame``'s entry; False when there was none."""
    folder = Path(folder)
    path = folder / FILE_NAME
    with _locked(folder):
        if not path.exists():
            return False
        data = _current(path, {})
        kept = [e for e in data["corrections"] if e.get("frame") != frame]
        if len(kept) == len(data["corrections"]):
            return False
        data["corrections"] = kept
        write_json(path, data, indent=1)
        return True


def read_corrections(path) -> Corrections:
    """Parse and check a corrections file; InputError naming the file and entry otherwise."""
    path = Path(path)
    data = load_json(path, "corrections file")
    if not is_corrections_file(data):
        raise InputError(f"{path}: not a kalicalib corrections file (no \"format\": "
                         f"\"{FORMAT}\")")
    items = data.get("corrections")
    if not isinstance(items, list):
        raise InputError(f"{path}: \"corrections\" must be a list")
    source = data.get("source") if isinstance(data.get("source"), dict) else {}
    entries: dict[int, Correction] = {}
    for i, item in enumerate(items):
        where = f"{path}: corrections[{i}]"
        if not isinstance(item, dict) or not isinstance(item.get("frame"), int) \
                or isinstance(item.get("frame"), bool) or item["frame"] < 0:
            raise InputError(f"{where}: expected an object with a whole \"frame\" ≥ 0")
        size = item.get("image_size")
        camera = camera_from_entry(item.get("camera"), where,
                                   tuple(size) if isinstance(size, list) and len(size) == 2
                                   else (960, 540))
        court = _points(item.get("court_points_cm"), None, f"{where}.court_points_cm")
        image = _points(item.get("image_points_px"), len(court), f"{where}.image_points_px")
        if item["frame"] in entries:
            raise InputError(f"{where}: frame {item['frame']} is corrected twice")
        entries[item["frame"]] = Correction(item["frame"], camera, court, image,
                                            item.get("image"), item.get("time_s"))
    return Corrections(path, str(data.get("court", "fiba")), source, entries)


def _points(value, n, where: str) -> np.ndarray:
    if value is None or (isinstance(value, list) and not value and not n):
        return np.zeros((0, 2))
    return as_array(value, (n, 2), where)


def labelled_frames(path, frames_dir, court: str | None = None) -> list[tuple[Path, Camera]]:
    """(image file, camera) of every corrected frame, for ``kalicalib adapt --labels``.

    Frames of a video are decoded from the video the review recorded and written as PNGs
    into ``frames_dir``; corrected images of a ``predict`` folder are used where they are.
    ``court``: the court adapted to; corrections of another are an InputError.
    """
    corrections = read_corrections(path)
    if not corrections.entries:
        raise InputError(f"{path}: holds no corrections")
    if court is not None and corrections.court != court:
        raise InputError(f"{path}: corrections of a {corrections.court} court, not {court}")
    out: list[tuple[Path, Camera]] = []
    wanted = {f: c for f, c in corrections.entries.items() if c.image is None}
    for c in corrections.entries.values():
        if c.image is not None:
            out.append((Path(c.image), c.camera))
    if wanted:
        video = corrections.source.get("input")
        if not isinstance(video, str):
            raise InputError(f"{path}: names no source video for its frames")
        frames_dir = Path(frames_dir)
        found = set()
        source = FrameSource(video)
        for frame in source.frames(min(wanted)):
            if frame.index in wanted:
                file = frames_dir / f"frame_{frame.index:06d}.png"
                write_image(file, frame.image)
                out.append((file, wanted[frame.index].camera))
                found.add(frame.index)
            if frame.index >= max(wanted):
                break
        missing = sorted(set(wanted) - found)
        if missing:
            raise InputError(f"{path}: frames {missing[:5]} are not in {video}")
    return out
