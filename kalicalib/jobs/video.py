"""``kalicalib video``: register every frame of a video into an output folder.

    OUT/cameras.jsonl     one line per frame: frame, time_s, shot, cut, source, confidence,
                          homography_court_to_image, camera (challenge entry)
    OUT/predictions.json  EvalAI format, one entry per frame
    OUT/summary.json      frames, shots, cuts, sources, keyframes, fps, where decoding stopped
    OUT/overlay.mp4       with ``--overlay``: court lines (+ minimap inset with ``--minimap``)
    OUT/minimap.mp4       with ``--minimap`` alone

A rerun into the same folder continues after the last frame written: ``cameras.jsonl`` is
appended line by line (online) or shot by shot (offline, each line carrying its shot's
length, so a shot cut short by a kill is dropped and redone whole). A rerun with other
settings starts over.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..challenge import camera_from_entry, write_predictions
from ..court import court_named
from ..errors import InputError, KalicalibError, as_array, one_line, printable
from ..files import (file_sha256, folder_lock, input_stamp, load_json, quoted,
                     remove_stale_temporaries, write_json)
from ..review.corrections import read_corrections
from ..video.io import FrameSource, VideoWriter
from ..video.registrar import SOURCES, FrameRegistration, VideoConfig, VideoRegistrar
from ..viz.minimap import MinimapAnnotator, minimap_size
from ..viz.overlay import draw_caption, draw_court
from .predict import weights_argument, weights_identity

MAX_ID = 2 ** 63 - 1  # --points ids are int64


def read_points(path) -> dict[int, tuple[np.ndarray, np.ndarray | None]]:
    """``--points`` file → frame → ((N, 2) image px, (N,) int64 ids or None).

    Several entries of one frame are merged (one entry per detection is a common layout);
    they must then all have ids or all have none."""
    data = load_json(path, "points file")
    if not isinstance(data, list):
        raise InputError(f"{quoted(path)}: expected a list of {{\"frame\", \"points\", \"ids\"}} "
                         "objects")
    out, where_of = {}, {}
    for i, item in enumerate(data):
        where = f"{quoted(path)}[{i}]"
        frame = item.get("frame") if isinstance(item, dict) else None
        if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame <= MAX_ID:
            raise InputError(f"{where}: expected an object with a \"frame\" number ≥ 0")
        pts = item.get("points") or np.zeros((0, 2))
        pts = as_array(pts, (None, 2), f"{where}.points")
        ids = item.get("ids")
        if ids is not None and (not isinstance(ids, list) or len(ids) != len(pts) or not all(
                isinstance(v, int) and not isinstance(v, bool) and abs(v) <= MAX_ID
                for v in ids)):
            raise InputError(f"{where}.ids: expected a list of {len(pts)} whole numbers "
                             f"(at most {MAX_ID} in size), got {one_line(repr(ids), 80)}")
        ids = None if ids is None else np.asarray(ids, np.int64)
        if frame in out:
            (old_pts, old_ids), first = out[frame], where_of[frame]
            if (old_ids is None) != (ids is None):
                raise InputError(f"{where}: frame {frame} is also given at {first}, one with "
                                 "ids and one without; give ids to all or none")
            pts = np.concatenate([old_pts, pts])
            ids = None if ids is None else np.concatenate([old_ids, ids])
        else:
            where_of[frame] = where
        out[frame] = (pts, ids)
    return out


def _valid_record(record) -> bool:
    """Whether a cameras.jsonl line holds everything a rerun reads from it."""
    try:
        ok = (isinstance(record["frame"], int) and isinstance(record["shot"], int)
              and isinstance(record["cut"], bool) and isinstance(record["source"], str)
              and isinstance(record["confidence"], (int, float))
              and isinstance(record["time_s"], (int, float)))
        return ok and camera_from_entry(record["camera"], "record") is not None
    except (KalicalibError, KeyError, TypeError, ValueError, AttributeError):
        return False


def _resume_point(path: Path, offline: bool) -> tuple[int, int, int, bool]:
    """(lines kept, next shot id, next frame, whether that frame starts a shot at a cut) of
    an existing cameras.jsonl. What a kill left half-written is truncated: a torn or damaged
    line and all after it; the last shot when it may be incomplete — offline, one with fewer
    lines than its length; online, always, since its frames' cameras depend on the shot's
    earlier ones, so it is redone from its first frame as the uninterrupted run did it."""
    if not path.exists():
        return 0, 0, 0, False
    good, offsets = [], [0]
    with open(path, "rb") as handle:
        for line in handle:
            try:
                record = json.loads(line)
            except ValueError:
                break
            if not line.endswith(b"\n") or not isinstance(record, dict) or \
                    not _valid_record(record) or (good and (
                        record["frame"] <= good[-1]["frame"] or
                        record["shot"] < good[-1]["shot"])):
                break
            good.append(record)
            offsets.append(offsets[-1] + len(line))
    cut = False
    if good:
        shot = good[-1]["shot"]
        first = next(i for i in range(len(good)) if good[i]["shot"] == shot)
        if not offline or len(good) - first != good[-1].get("shot_frames", len(good) - first):
            cut = bool(good[first]["cut"])
            good = good[:first]
        else:
            cut = True  # offline shots end at a cut: the next one starts with it
    with open(path, "r+b") as handle:
        handle.truncate(offsets[len(good)])
    if not good:
        return 0, 0, 0, False
    return len(good), good[-1]["shot"] + 1, good[-1]["frame"] + 1, cut


def video(input_path, out_dir, weights=None, mode: str = "offline", start_s=None, end_s=None,
          overlay: bool = False, minimap: bool = False, points_path=None, court: str = "fiba",
          keyframe_every: int = 25, fps: float = 25.0, progress: bool = True,
          backend: str | None = None, keyframe_voting: str = "unfollowed",
          corrections_path=None, registrar=None, precision: str | None = None,
          search: bool = True) -> dict:
    """Register ``input_path`` (video or image folder) into ``out_dir``; returns the summary.

    ``corrections_path``: a ``corrections.json`` of ``kalicalib review``; its frames keep
    their corrected cameras and anchor their shots (:meth:`VideoRegistrar.run`).
    ``registrar``: the keyframe registrar of ``weights`` already loaded
    (:meth:`VideoRegistrar.load_registrar`, e.g. by a ``kalicalib batch`` worker), used
    instead of loading it; the outputs are the same. ``backend``, ``precision``: the
    network's runtime (:func:`~kalicalib.registration.backends.load_backend`). ``weights``
    may be a list (experts pooled); ``search``: the keyframes' likelihood chooser and
    global search."""
    court_spec = court_named(court)
    source = FrameSource(input_path, start_s, end_s, fps)
    points = read_points(points_path) if points_path else None
    corrections = _read_corrections(corrections_path, court, source.size) \
        if corrections_path else None
    config = VideoConfig(mode=mode, keyframe_every=keyframe_every, court=court_spec,
                         keyframe_voting=keyframe_voting)
    registrations = (VideoRegistrar.from_checkpoint(weights, config, backend=backend,
                                                    precision=precision, search=search)
                     if registrar is None else VideoRegistrar(registrar, config))
    for note in (registrations.registrar.court_note, registrations.registrar.rescue_note):
        if note:
            print(f"note: {printable(note)}", file=sys.stderr)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{quoted(out_dir)}: exists and is not a folder")
    with folder_lock(out_dir, "kalicalib video"):
        remove_stale_temporaries(out_dir)
        identity = {"input": str(Path(input_path).resolve()),
                    "input_stamp": input_stamp(source.files), "start_s": source.start_s,
                    "end_s": None if end_s is None else source.end_s, "mode": mode,
                    "keyframe_every": keyframe_every, "keyframe_voting": keyframe_voting,
                    "court": court,
                    "points": str(points_path) if points_path else None,
                    "weights": weights_identity(weights, "video" + ("" if search else ", no search"))}
        if corrections_path:  # absent without: earlier runs still resume
            identity["corrections"] = file_sha256(corrections_path, "corrections file")[:16]
        cameras = out_dir / "cameras.jsonl"
        run_file = out_dir / "run.json"
        if run_file.exists() and _saved_identity(run_file) != identity:
            cameras.unlink(missing_ok=True)  # other settings or input (or damaged): start over
        write_json(run_file, identity)
        kept, next_shot, next_frame, first_cut = _resume_point(cameras, mode == "offline")
        t0 = time.perf_counter()
        total = source.expected_frames
        bar = tqdm(total=total, initial=kept if total else 0, unit="frame", desc="video",
                   disable=not progress, dynamic_ncols=True)
        done = 0
        with open(cameras, "a") as handle:
            pending: list[str] = []
            for reg in registrations.run(source.frames(next_frame), _mask_points(points),
                                         first_shot=next_shot, first_cut=first_cut,
                                         corrections=corrections):
                if done == 0 and kept and mode == "offline":
                    reg.cut = True  # an offline run writes whole shots: it stopped at a cut
                pending.append(reg)
                done += 1
                bar.update(1)
                if mode == "online" or _shot_complete(pending):
                    _write_lines(handle, pending, mode)  # keeps what it did not write
            _write_lines(handle, pending, mode)
        bar.close()
        elapsed = time.perf_counter() - t0
        records = [json.loads(line) for line in open(cameras)]
        if not records:
            after = f" at or after --start {source.start_s:g} s" if source.start_s else ""
            raise InputError(f"{quoted(input_path)}: no frame could be decoded{after}"
                             + (f" ({source.stopped})" if source.stopped else ""))
        by_frame = {r["frame"]: camera_from_entry(r["camera"], f"frame {r['frame']}")
                    for r in records}
        first = min(by_frame) if source.start_s else 0
        write_predictions(out_dir / "predictions.json",  # {} for a frame that was not read
                          [by_frame.get(i) for i in range(first, max(by_frame) + 1)])
        if overlay or minimap:
            _write_videos(source, records, out_dir, overlay, minimap, points, court_spec,
                          progress)
        summary = {
            "input": str(input_path), "frames": len(records),
            "shots": len({r["shot"] for r in records}), "cuts": sum(r["cut"] for r in records),
            "sources": {s: sum(r["source"] == s for r in records) for s in SOURCES},
            "keyframes_this_run": registrations.stats["keyframes"],
            "tracking_lost_this_run": registrations.stats["tracking_lost"],
            "frames_this_run": done, "resumed_from_frame": next_frame if kept else None,
            "fps_this_run": round(done / elapsed, 2) if elapsed > 0 else None,
            "stopped": source.stopped, "unreadable_frames": source.skipped, "mode": mode,
        }
        write_json(out_dir / "summary.json", summary)
    return summary


def _saved_identity(run_file: Path):
    """The settings a run.json holds; None when it is damaged (the run then starts over)."""
    try:
        return load_json(run_file, "run file")
    except InputError:
        return None


def _read_corrections(path, court: str, size) -> dict:
    """Frame → corrected camera of a ``corrections.json`` (:mod:`kalicalib.review`)."""
    corrections = read_corrections(path)
    if corrections.source.get("kind", "video") != "video":
        raise InputError(f"{path}: corrections of a {corrections.source.get('kind')} "
                         "folder, not of a video")
    if corrections.court != court:
        raise InputError(f"{path}: corrections of a {corrections.court} court, the video is "
                         f"registered on {court} (--court)")
    for frame, c in corrections.entries.items():
        if c.camera.image_size is not None and tuple(c.camera.image_size) != tuple(size):
            raise InputError(f"{path}: frame {frame} was corrected at {c.camera.image_size}, "
                             f"the video is {tuple(size)}")
    return {frame: c.camera for frame, c in corrections.entries.items()}


def _mask_points(points) -> dict | None:
    return None if points is None else {f: pts for f, (pts, _) in points.items()}


def _shot_complete(pending) -> bool:
    """Offline registrations arrive a whole shot at a time: flush when a shot is done."""
    return len(pending) >= 2 and pending[-1].shot != pending[-2].shot


def _write_lines(handle, regs, mode: str) -> None:
    """Whole shots (offline) or single frames, each line flushed: a kill loses at most the
    line being written, which the next run detects and drops."""
    if not regs:
        return
    if mode == "offline" and len(regs) >= 2 and regs[-1].shot != regs[-2].shot:
        head, tail = regs[:-1], regs[-1:]
    else:
        head, tail = regs, []
    sizes = {}
    for r in head:
        sizes[r.shot] = sizes.get(r.shot, 0) + 1
    for r in head:
        record = r.to_dict()
        if mode == "offline":
            record["shot_frames"] = sizes[r.shot]
        handle.write(json.dumps(record) + "\n")
    handle.flush()
    regs[:] = tail


def _write_videos(source: FrameSource, records, out_dir: Path, overlay: bool, minimap: bool,
                  points, court, progress: bool) -> None:
    by_frame = {r["frame"]: r for r in records}
    t0 = min(r["time_s"] for r in records)  # the overlay starts with its first frame
    annotator = MinimapAnnotator(court=court)
    writer = VideoWriter(out_dir / ("overlay.mp4" if overlay else "minimap.mp4"), source.fps,
                         source.size if overlay else minimap_size(court, annotator.style),
                         preset="ultrafast", timed=True)  # a preview: speed over file size;
    # timed as the source: a variable-frame-rate video's overlay lasts as long as it
    with writer:
        for frame in tqdm(source.frames(), total=len(records), unit="frame", desc="overlay",
                          disable=not progress):
            record = by_frame.get(frame.index)
            if record is None:
                continue
            camera = camera_from_entry(record["camera"], f"frame {frame.index}")
            view = FrameRegistration(frame.index, frame.time_s, record["shot"], record["cut"],
                                     record["source"], record["confidence"], camera)
            pts, ids = points.get(frame.index, (None, None)) if points else (None, None)
            if overlay:
                image = draw_court(frame.image, camera, court)
                image = draw_caption(image, f"frame {frame.index}  shot {record['shot']}  "
                                     f"{record['source']}  confidence {record['confidence']:.2f}")
                if minimap:
                    image = annotator.annotate(image, view, pts, ids)
            else:
                image = annotator.render(view, pts, ids)
            writer.write(image, frame.time_s - t0)


def run(args) -> int:
    """``kalicalib video``: exit 0 when frames were registered (a truncated tail is
    reported, not an error), 2 on bad input."""
    summary = video(args.input, args.out, weights=weights_argument(args), mode=args.mode,
                    start_s=args.start, end_s=args.end, overlay=args.overlay,
                    minimap=args.minimap, points_path=args.points, court=args.court,
                    keyframe_every=args.keyframe_every, fps=args.fps, progress=not args.quiet,
                    backend=args.backend, keyframe_voting=args.keyframe_voting,
                    corrections_path=args.corrections, precision=args.precision,
                    search=not args.no_search)
    for item in summary["unreadable_frames"]:
        print(f"error: frame {item['frame']}: {printable(item['error'])}", file=sys.stderr)
    if summary["stopped"]:
        print(f"note: {quoted(args.input)}: {summary['stopped']}; every decodable frame was "
              "processed",
              file=sys.stderr)
    counts = ", ".join(f"{n} {s}" for s, n in summary["sources"].items()
                       if n or s != "corrected")
    print(f"{summary['frames']} frames, {summary['shots']} shots, {summary['cuts']} cuts "
          f"({counts}) at {summary['fps_this_run']} frames/s → {quoted(args.out)}")
    return 0
