"""The frames a venue adaptation learns from: images, folders and videos, sampled evenly.

Videos are decoded with :class:`~kalicalib.video.io.FrameSource` and sampled at an even
stride so that ``max_frames`` spread over all inputs; a frame that looks like the last one
kept from the same input (mean absolute difference of 96×54 grey thumbnails below
``min_difference`` grey levels: a static shot, a paused replay) is skipped. Unreadable
images are recorded and skipped.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import InputError
from ..files import read_image
from ..jobs.predict import collect_inputs
from ..video.cuts import thumbnail
from ..video.io import FrameSource

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".m4v", ".webm", ".ts")
THUMBNAIL = (96, 54)


@dataclass
class SampledFrame:
    key: str  # "<path>" for an image, "<path>#<frame index>" for a video frame
    image: np.ndarray  # (H, W, 3) BGR uint8
    group: str  # the input it came from: neighbours within a group are compared
    index: int  # frame index within a video (0 for an image)


@dataclass
class Sampling:
    frames_seen: int = 0
    near_duplicates: int = 0
    unreadable: list[dict] = field(default_factory=list)


def split_inputs(inputs: list[str]) -> tuple[list[Path], list[Path]]:
    """(video files, image files) of the command line's inputs (folders and globs expanded;
    a folder holding videos gives its videos)."""
    videos, others = [], []
    for text in inputs:
        path = Path(text)
        if not path.exists() and not glob.has_magic(text):
            raise InputError(f"{path}: not found")
        if path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES:
            videos.append(path)
        elif path.is_dir() and any(p.suffix.lower() in VIDEO_SUFFIXES for p in path.iterdir()):
            videos += sorted(p for p in path.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
        else:
            others.append(text)
    images = collect_inputs(others) if others else []
    if not videos and not images:
        raise InputError("adapt: no inputs given")
    return videos, images


def sample_frames(inputs: list[str], max_frames: int = 500, min_difference: float = 2.0,
                  stats: Sampling | None = None) -> Iterator[SampledFrame]:
    """Up to ``max_frames`` frames of ``inputs``, spread evenly, near-duplicates skipped."""
    stats = stats if stats is not None else Sampling()
    videos, images = split_inputs(inputs)
    sources = [FrameSource(v) for v in videos]
    lengths = [s.expected_frames or 1 for s in sources]
    total = len(images) + sum(lengths)
    stride = max(1, int(np.ceil(total / max(1, max_frames))))
    kept = 0
    last: dict[str, np.ndarray] = {}

    def fresh(group: str, image: np.ndarray) -> bool:
        grey = thumbnail(image, THUMBNAIL)[0]
        if group in last and np.abs(grey - last[group]).mean() < min_difference:
            stats.near_duplicates += 1
            return False
        last[group] = grey
        return True

    for k, path in enumerate(images[::stride]):
        if kept >= max_frames:
            return
        stats.frames_seen += 1
        try:
            image = read_image(path)
        except InputError as exc:
            stats.unreadable.append({"input": str(path), "error": str(exc)})
            continue
        if fresh(str(path.parent), image):
            kept += 1
            yield SampledFrame(str(path), image, str(path.parent), 0)
    for source in sources:
        for frame in source.frames():
            if kept >= max_frames:
                return
            if frame.index % stride:
                continue
            stats.frames_seen += 1
            if fresh(str(source.path), frame.image):
                kept += 1
                yield SampledFrame(f"{source.path}#{frame.index}", frame.image,
                                   str(source.path), frame.index)
        if source.stopped:
            stats.unreadable.append({"input": str(source.path), "error": source.stopped})


__all__ = ["SampledFrame", "Sampling", "sample_frames", "split_inputs", "VIDEO_SUFFIXES"]
