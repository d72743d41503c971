"""Frames in, video out: a video file (PyAV) or a folder of images → :class:`Frame` stream.

Frames are numbered from the start of the input, 0, 1, 2 …: for a video file the index is
the rank of each decoded frame's timestamp among the stream's packets, so a seek
(``--start``, a resumed run) gives the same numbers as decoding from the beginning, and a
variable-frame-rate video gets one number per frame and its real times. A decoding error
after the first frame ends the stream cleanly: :attr:`FrameSource.stopped` says where and
why.
"""

from __future__ import annotations

import bisect
import math
import os
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterator

import av
import numpy as np

from ..errors import InputError, one_line
from ..files import (IMAGE_SUFFIXES, _check_writable, make_folder, natural_key, quoted,
                     read_image, temporary_path)

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".m4v", ".webm")
MAX_FPS = 1000.0  # a folder's --fps: more is not a video


@dataclass
class Frame:
    """One decoded frame: its index from the start of the input, time in s, BGR pixels."""

    index: int
    time_s: float
    image: np.ndarray


def check_seconds(value, name: str) -> float | None:
    """``value`` as seconds: None stays None; NaN, infinite or negative is an InputError."""
    if value is None:
        return None
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected seconds, got {value!r}") from None
    if not math.isfinite(seconds) or seconds < 0:
        raise InputError(f"{name}: expected a finite number of seconds ≥ 0, got {value!r}")
    return seconds


def check_fps(value) -> float:
    """A frame rate in (0, MAX_FPS] frames/s, else an InputError naming ``--fps``."""
    try:
        fps = float(value)
    except (TypeError, ValueError):
        raise InputError(f"--fps: expected frames per second, got {value!r}") from None
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise InputError(f"--fps: expected frames per second in (0, {MAX_FPS}], got {value!r}")
    return fps


class FrameSource:
    """The frames of ``path`` (a video file or a folder of images), optionally a time range.

    A video's frames are numbered in presentation order and timed by the stream's own
    timestamps (a variable-frame-rate video keeps its real times, one frame per decoded
    frame); a folder's frame i is at ``i / fps`` s.

    Args:
        path: a video (mp4, mov, mkv, avi …) or a folder of images (natural order).
        start_s: only frames with ``start_s <= t`` (None: from the first frame).
        end_s: only frames with ``t < end_s`` (None: to the last frame). Both finite
            seconds ≥ 0.
        fps: frame rate of an image folder (a video's comes from its stream).
    Raises:
        InputError: missing input, not a video, no video stream, empty folder, a time range
            that is not one or starts after the input ends.
    """

    def __init__(self, path, start_s: float | None = None, end_s: float | None = None,
                 fps: float = 25.0):
        self.path = Path(path)
        self.start_s = check_seconds(start_s, "--start") or 0.0
        end = check_seconds(end_s, "--end")
        self.end_s = float("inf") if end is None else end
        if self.end_s <= self.start_s:
            raise InputError(f"--end {end:g} must be after --start {self.start_s:g}")
        self.stopped: str | None = None  # why decoding ended early, if it did
        self.skipped: list[dict] = []  # frames of an image folder that could not be read
        self._pts: list[int] | None = None  # a video's frame timestamps, when needed
        if not self.path.exists():
            raise InputError(f"{quoted(self.path)}: not found")
        if self.path.is_dir():
            self._images = sorted((p for p in self.path.iterdir()
                                   if p.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)
            if not self._images:
                raise InputError(f"{quoted(self.path)}: no images "
                                 f"({', '.join(IMAGE_SUFFIXES)}) in folder")
            self.files = list(self._images)  # what the frames are read from
            self.fps = check_fps(fps)
            self.n_frames = len(self._images)
            self._check_start(self.n_frames / self.fps)
            self.size = self._first_readable_size()
            return
        self._images, self.files = None, [self.path]
        container = self._open()
        stream = container.streams.video[0]
        self.fps = float(stream.average_rate or stream.guessed_rate or fps)
        self.size = (int(stream.codec_context.width), int(stream.codec_context.height))
        self.n_frames = int(stream.frames) or None  # a header estimate; may be absent
        if self.n_frames is None and stream.duration and stream.time_base:
            self.n_frames = int(round(float(stream.duration * stream.time_base) * self.fps))
        base, origin = stream.time_base, stream.start_time or 0
        container.close()
        if self.size[0] <= 0 or self.size[1] <= 0:
            raise InputError(f"{quoted(self.path)}: video stream has no frame size")
        if self.start_s > 0:  # the last frame's time, from the packets: exact
            stamps = self._timestamps()
            if stamps:
                self._check_start(float((stamps[-1] - origin) * base), last_frame=True)

    def _check_start(self, end_s: float, last_frame: bool = False) -> None:
        if self.start_s > end_s if last_frame else self.start_s >= end_s:
            what = f"its last frame is at {end_s:.2f} s" if last_frame else \
                f"it lasts {end_s:.2f} s"
            raise InputError(f"--start {self.start_s:g}: after the end of "
                             f"{quoted(self.path)} ({what})")

    def _first_readable_size(self) -> tuple[int, int]:
        """The size of the folder's first readable image (unreadable ones are skipped and
        recorded as the frames are read, wherever they are)."""
        for path in self._images:
            try:
                return tuple(read_image(path).shape[1::-1])
            except InputError:
                continue
        raise InputError(f"{quoted(self.path)}: none of its {len(self._images)} images is "
                         "readable")

    def _open(self):
        try:
            container = av.open(str(self.path))
        except (av.error.FFmpegError, UnicodeDecodeError) as exc:
            raise InputError(f"{quoted(self.path)}: not a readable video ({one_line(exc)})"
                             ) from None
        if not container.streams.video:
            container.close()
            raise InputError(f"{quoted(self.path)}: has no video stream")
        return container

    @property
    def expected_frames(self) -> int | None:
        """Frames in the selected range, from the header (None if unknown)."""
        if self.n_frames is None:
            return None
        lo = min(self.n_frames, math.ceil(min(self.start_s * self.fps, 1e15) - 1e-6))
        hi = self.n_frames if not np.isfinite(self.end_s) else min(
            self.n_frames, math.ceil(min(self.end_s * self.fps, 1e15) - 1e-6))
        return max(0, hi - lo)

    def frames(self, from_index: int = 0) -> Iterator[Frame]:
        """Decode frames with ``index >= from_index`` (and in the time range), in order."""
        if self._images is not None:
            first = max(int(from_index), min(self.n_frames, math.ceil(
                min(self.start_s * self.fps, 1e15) - 1e-6)))
            yield from self._folder_frames(first)
        else:
            yield from self._video_frames(max(0, int(from_index)))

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

    def _timestamps(self) -> list[int]:
        """Every frame's presentation timestamp (stream time base), sorted: read from the
        packets, nothing decoded. Frame k of the video is the k-th of these, so a seek
        numbers frames as decoding from the start does."""
        if self._pts is None:
            container = self._open()
            try:
                stream = container.streams.video[0]
                stamps = []
                try:
                    for packet in container.demux(stream):
                        stamp = packet.pts if packet.pts is not None else packet.dts
                        if stamp is not None and packet.size:
                            stamps.append(int(stamp))
                except (av.error.FFmpegError, ValueError):
                    pass  # a damaged tail: decoding stops there too
            finally:
                container.close()
            self._pts = sorted(stamps)
        return self._pts

    def _video_frames(self, first: int) -> Iterator[Frame]:
        seek = first > 0 or self.start_s > 0
        stamps = self._timestamps() if seek else None
        if stamps is not None and first >= len(stamps) and stamps:
            return
        container = self._open()
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            base = stream.time_base
            t0 = float(stream.start_time * base) if stream.start_time else 0.0
            if seek:  # to the key frame before the target, then decode forward
                target_s = self.start_s
                if stamps and first > 0:
                    target_s = max(target_s, float((stamps[first] - (stream.start_time or 0))
                                                   * base))
                container.seek(int(max(0.0, target_s - 1.0) / base + (stream.start_time or 0)),
                               stream=stream, backward=True)
            last = -1
            decoded = container.decode(stream)
            while True:
                try:
                    frame = next(decoded)
                except StopIteration:
                    if self.n_frames and last + 1 < self.n_frames and \
                            (last + 1) / self.fps < self.end_s:
                        self.stopped = (f"the stream ends after frame {last} of the {self.n_frames} "
                                        "its header announces (truncated?)")
                    return
                except (av.error.FFmpegError, ValueError) as exc:
                    self.stopped = f"decoding stopped after frame {last}: {one_line(exc)}"
                    return
                t = float(frame.time) - t0 if frame.time is not None else None
                if stamps and frame.pts is not None:
                    index = max(last + 1, bisect.bisect_left(stamps, int(frame.pts)))
                elif seek and t is not None:  # no packet timestamps: the nominal rate's
                    index = max(last + 1, int(round(t * self.fps)))
                else:
                    index = last + 1
                t = index / self.fps if t is None else t
                last = index
                if index < first or t < self.start_s - 1e-9:
                    continue
                if t >= self.end_s:
                    return
                yield Frame(index, t, frame.to_ndarray(format="bgr24"))
        finally:
            container.close()


class VideoWriter:
    """H.264 MP4 writer (PyAV), written to a temporary file and renamed on :meth:`close`.

    ``with VideoWriter(path, fps, (W, H)) as out: out.write(bgr)``; an exception inside the
    ``with`` removes the temporary file and leaves any earlier ``path`` untouched. With
    ``timed=True`` each frame is written at the time it is given (``write(bgr, time_s)``,
    on a 90 kHz clock): a variable-frame-rate source keeps its timing.
    """

    CLOCK = 90_000  # ticks per second of a timed video

    def __init__(self, path, fps: float, size: tuple[int, int], crf: int = 20,
                 preset: str = "veryfast", timed: bool = False):
        self.path = Path(path)
        _check_writable(self.path)
        make_folder(self.path.parent)
        self.size = (int(size[0]) // 2 * 2, int(size[1]) // 2 * 2)  # yuv420p needs even sizes
        self._tmp = temporary_path(self.path)
        # faststart: the index goes first, so a truncated copy still decodes up to the cut
        try:
            self._container = av.open(str(self._tmp), "w", format="mp4",
                                      options={"movflags": "+faststart"})
        except (av.error.FFmpegError, OSError) as exc:
            raise InputError(f"{quoted(self.path)}: cannot be written ({one_line(exc)})"
                             ) from None
        rate = Fraction(fps).limit_denominator(1001)  # 29.97 stays 30000/1001
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width, self._stream.height = self.size
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(int(crf)), "preset": preset}
        self.timed, self._last_pts = timed, -1
        if timed:
            self._stream.codec_context.time_base = Fraction(1, self.CLOCK)
        self.frames = 0

    def write(self, image_bgr: np.ndarray, time_s: float | None = None) -> None:
        """Append one (H, W, 3) uint8 BGR frame (cropped to even sizes); ``time_s``: when it
        is shown (a timed writer; a time not after the last one's moves one tick on)."""
        image = np.ascontiguousarray(image_bgr[: self.size[1], : self.size[0]])
        if image.shape[:2] != (self.size[1], self.size[0]):
            raise InputError(f"{quoted(self.path)}: frame of {image.shape[1]}x{image.shape[0]}, "
                             f"the video is {self.size[0]}x{self.size[1]}")
        frame = av.VideoFrame.from_ndarray(image, format="bgr24")
        if self.timed:
            if time_s is None:
                raise InputError(f"{quoted(self.path)}: a timed video needs each frame's time")
            self._last_pts = max(self._last_pts + 1, int(round(float(time_s) * self.CLOCK)))
            frame.pts, frame.time_base = self._last_pts, Fraction(1, self.CLOCK)
        for packet in self._stream.encode(frame):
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
