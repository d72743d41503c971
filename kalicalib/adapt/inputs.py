"""The frames a venue adaptation learns from: videos and images, sampled evenly.

Videos are decoded with :class:`~kalicalib.video.io.FrameSource` and sampled at an even
stride so that ``max_frames`` spread over all inputs; a frame that looks like the last one
kept from the same input (mean absolute difference of 96×54 grey thumbnails below
``min_difference`` grey levels: a static shot, a paused replay) is skipped. Unreadable
images are recorded and skipped.

A folder of images is a video (:func:`is_sequence_folder`) when its names and its pictures
both say so: at least ``MIN_SEQUENCE_IMAGES`` images, every name one prefix + a frame number
+ one suffix, the numbers contiguous; and consecutive images continuous, at least half of
``SEQUENCE_PAIRS`` neighbouring pairs spread over the folder differing by less than
``SEQUENCE_MAX_CHANGE`` (the cut detector's thumbnail difference, grey levels: a fast pan of
a rendered game reaches 12, two stills of one arena 90–140). A folder of stills named 0.png,
1.png … (``kalicalib render --random``) has the names but not the continuity.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import InputError
from ..files import IMAGE_SUFFIXES, read_image
from ..video.cuts import CutConfig, thumbnail
from ..video.io import FrameSource

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".m4v", ".webm", ".ts")
THUMBNAIL = (96, 54)
MIN_SEQUENCE_IMAGES = 10  # fewer images are stills, whatever their names
SEQUENCE_PAIRS = 8  # neighbouring pairs whose continuity is checked
SEQUENCE_MAX_CHANGE = 30.0  # grey levels (CutDetector.difference) between continuous frames
_NUMBERED = re.compile(r"^(.*?)(\d+)(\D*)$")  # prefix, frame number, suffix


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


def is_video(path: Path) -> bool:
    return path.suffix.lower() in VIDEO_SUFFIXES


def is_sequence_folder(folder: Path) -> bool:
    """Whether ``folder``'s images are the consecutive frames of a video (module doc)."""
    images = [p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    if len(images) < MIN_SEQUENCE_IMAGES:
        return False
    parts = [_NUMBERED.match(p.name) for p in images]
    if not all(parts) or len({(m[1], m[3]) for m in parts}) != 1:
        return False
    numbers = sorted(int(m[2]) for m in parts)
    if numbers[-1] - numbers[0] != len(numbers) - 1 or len(set(numbers)) != len(numbers):
        return False
    by_number = {int(m[2]): p for m, p in zip(parts, images)}
    starts = np.linspace(numbers[0], numbers[-1] - 1, min(SEQUENCE_PAIRS, len(numbers) - 1))
    continuous = []
    for n in sorted({int(round(s)) for s in starts}):
        try:
            a, b = (thumbnail(read_image(by_number[k]), CutConfig.thumbnail) for k in (n, n + 1))
        except InputError:
            continue
        change = (np.abs(a[0] - b[0]).mean()  # CutDetector.difference of the pair
                  + CutConfig.histogram_weight * np.abs(a[1] - b[1]).sum())
        continuous.append(change < SEQUENCE_MAX_CHANGE)
    return bool(continuous) and 2 * sum(continuous) >= len(continuous)


def sample_frames(videos: list[Path], images: list[Path], max_frames: int = 500,
                  min_difference: float = 2.0, stats: Sampling | None = None
                  ) -> Iterator[SampledFrame]:
    """Up to ``max_frames`` frames of video files and image files, spread evenly,
    near-duplicates skipped."""
    stats = stats if stats is not None else Sampling()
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

    for path in images[::stride]:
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


__all__ = ["SampledFrame", "Sampling", "is_sequence_folder", "is_video", "sample_frames",
           "VIDEO_SUFFIXES"]
