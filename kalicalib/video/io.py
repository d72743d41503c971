"""Frames in, video out: a video file (PyAV) or a folder of images → :class:`Frame` stream.

Frames are numbered from the start of the input, 0, 1, 2 …: for a video file the index is
``round((t - t0) · fps)`` of each decoded frame's timestamp, so a seek (``--start``, a
resumed run) gives the same numbers as decoding from the beginning. A decoding error after
the first frame ends the stream cleanly: :attr:`FrameSource.stopped` says where and why.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterator

import av
import numpy as np

from ..errors import InputError, one_line
from ..files import IMAGE_SUFFIXES, _check_writable, natural_key, read_image

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".m4v", ".webm")


@dataclass
class Frame:
    """One decoded frame: its index from the start of the input, time in s, BGR pixels."""

    index: int
    time_s: float
    image: np.ndarray


class FrameSource:
    """The frames of ``path`` (a video file or a folder of images), optionally a time range.

    Args:
        path: a video (mp4, mov, mkv, avi …) or a folder of images (natural order).
        start_s: only frames with ``start_s <= t`` (None: from the first frame).
        end_s: only frames with ``t < end_s`` (None: to the last frame).
        fps: frame rate of an image folder (a video's comes from its stream).
    Raises:
        InputError: missing input, not a video, no video stream, empty folder.
    """

    def __init__(self, path, start_s: float | None = None, end_s: float | None = None,
                 fps: float = 25.0):
        self.path = Path(path)
        self.start_s = max(0.0, float(start_s or 0.0))
        self.end_s = float("inf") if end_s is None else float(end_s)
        if self.end_s <= self.start_s:
            raise InputError(f"--end {end_s} must be after --start {self.start_s:g}")
        self.stopped: str | None = None  # why decoding ended early, if it did
        self.skipped: list[dict] = []  # frames of an image folder that could not be read
        if not self.path.exists():
            raise InputError(f"{self.path}: not found")
        if self.path.is_dir():
            self._images = sorted((p for p in self.path.iterdir()
                                   if p.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)
            if not self._images:
                raise InputError(f"{self.path}: no images ({', '.join(IMAGE_SUFFIXES)}) in folder")
            self.fps = float(fps)
            self.n_frames = len(self._images)
            self.size = tuple(read_image(self._images[0]).shape[1::-1])
            return
        self._images = None
        container = self._open()
        stream = container.streams.video[0]
        self.fps = float(stream.average_rate or stream.guessed_rate or fps)
        self.size = (int(stream.codec_context.width), int(stream.codec_context.height))
        self.n_frames = int(stream.frames) or None  # a header estimate; may be absent
        if self.n_frames is None and stream.duration and stream.time_base:
            self.n_frames = int(round(float(stream.duration * stream.time_base) * self.fps))
        container.close()
        if self.size[0] <= 0 or self.size[1] <= 0:
            raise InputError(f"{self.path}: video stream has no frame size")

    def _open(self):
        try:
            container = av.open(str(self.path))
        except (av.error.FFmpegError, UnicodeDecodeError) as exc:
            raise InputError(f"{self.path}: not a readable video ({one_line(exc)})") from None
        if not container.streams.video:
            container.close()
            raise InputError(f"{self.path}: has no video stream")
        return container

    @property
    def expected_frames(self) -> int | None:
        """Frames in the selected range, from the header (None if unknown)."""
        if self.n_frames is None:
            return None
        lo = int(np.ceil(self.start_s * self.fps - 1e-6))
        hi = self.n_frames if not np.isfinite(self.end_s) else min(
            self.n_frames, int(np.ceil(self.end_s * self.fps - 1e-6)))
        return max(0, hi - lo)

    def frames(self, from_index: int = 0) -> Iterator[Frame]:
        """Decode frames with ``index >= from_index`` (and in the time range), in order."""
        first = max(int(from_index), int(np.ceil(self.start_s * self.fps - 1e-6)))
        if self._images is not None:
            yield from self._folder_frames(first)
        else:
            yield from self._video_frames(first)

    def _folder_frames(self, first: int) -> Iterator[Frame]:
        for i in range(first, len(self._images)):
            t = i / self.fps
            if t >= self.end_s:
                return
            try:
                image = read_image(self._images[i])
            except InputError as exc:  # one unreadable frame: recorded, the stream goes on
                self.skipped.append({"frame": i, "error": str(exc)})
                continue
            yield Frame(i, t, image)

    def _video_frames(self, first: int) -> Iterator[Frame]:
        container = self._open()
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            t0 = float(stream.start_time * stream.time_base) if stream.start_time else 0.0
            if first > 0:  # to the key frame before the target, then decode forward
                container.seek(int(max(0.0, first / self.fps - 1.0) / stream.time_base + (
                    stream.start_time or 0)), stream=stream, backward=True)
            last = -1
            decoded = container.decode(stream)
            while True:
                try:
                    frame = next(decoded)
                except StopIteration:
                    if self.n_frames and last + 1 < self.n_frames and (last + 1) / self.fps < self.end_s:
                        self.stopped = (f"the stream ends after frame {last} of the {self.n_frames} "
                                        "its header announces (truncated?)")
                    return
                except (av.error.FFmpegError, ValueError) as exc:
                    self.stopped = f"decoding stopped after frame {last}: {one_line(exc)}"
                    return
                t = float(frame.time) - t0 if frame.time is not None else (last + 1) / self.fps
                index = max(last + 1, int(round(t * self.fps)))
                last = index
                if index < first:
                    continue
                if t >= self.end_s:
                    return
                yield Frame(index, index / self.fps, frame.to_ndarray(format="bgr24"))
        finally:
            container.close()


class VideoWriter:
    """H.264 MP4 writer (PyAV), written to a temporary file and renamed on :meth:`close`.

    ``with VideoWriter(path, fps, (W, H)) as out: out.write(bgr)``; an exception inside the
    ``with`` removes the temporary file and leaves any earlier ``path`` untouched.
    """

    def __init__(self, path, fps: float, size: tuple[int, int], crf: int = 20,
                 preset: str = "veryfast"):
        self.path = Path(path)
        _check_writable(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.size = (int(size[0]) // 2 * 2, int(size[1]) // 2 * 2)  # yuv420p needs even sizes
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        # faststart: the index goes first, so a truncated copy still decodes up to the cut
        self._container = av.open(str(self._tmp), "w", format="mp4",
                                  options={"movflags": "+faststart"})
        rate = Fraction(fps).limit_denominator(1001)  # 29.97 stays 30000/1001
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width, self._stream.height = self.size
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(int(crf)), "preset": preset}
        self.frames = 0

    def write(self, image_bgr: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 BGR frame (cropped to even sizes)."""
        image = np.ascontiguousarray(image_bgr[: self.size[1], : self.size[0]])
        if image.shape[:2] != (self.size[1], self.size[0]):
            raise InputError(f"{self.path}: frame of {image.shape[1]}x{image.shape[0]}, the video "
                             f"is {self.size[0]}x{self.size[1]}")
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(image, format="bgr24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        self._container.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
