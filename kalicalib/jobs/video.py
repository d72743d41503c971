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
from ..errors import InputError, as_array
from ..files import folder_lock, load_json, remove_stale_temporaries, write_json
from ..video.io import FrameSource, VideoWriter
from ..video.registrar import SOURCES, FrameRegistration, VideoConfig, VideoRegistrar
from ..viz.minimap import MinimapAnnotator, minimap_size
from ..viz.overlay import draw_caption, draw_court
from .predict import weights_identity

def read_points(path) -> dict[int, tuple[np.ndarray, np.ndarray | None]]:
    """``--points`` file → frame → ((N, 2) image px, (N,) ids or None)."""
    data = load_json(path, "points file")
    if not isinstance(data, list):
        raise InputError(f"{path}: expected a list of {{\"frame\", \"points\", \"ids\"}} objects")
    out = {}
    for i, item in enumerate(data):
        where = f"{path}[{i}]"
        if not isinstance(item, dict) or not isinstance(item.get("frame"), int):
            raise InputError(f"{where}: expected an object with an integer \"frame\"")
        pts = item.get("points") or np.zeros((0, 2))
        pts = as_array(pts, (None, 2), f"{where}.points")
        ids = item.get("ids")
        if ids is not None and (len(ids) != len(pts) or not all(isinstance(v, int) for v in ids)):
            raise InputError(f"{where}.ids: expected {len(pts)} integers, got {ids!r}")
        out[item["frame"]] = (pts, None if ids is None else np.asarray(ids, int))
    return out


def _resume_point(path: Path, offline: bool) -> tuple[int, int, int]:
    """(lines kept, next shot id, next frame) of an existing cameras.jsonl; truncates what a
    kill left half-written (a torn line; offline: a shot with fewer lines than its length)."""
    if not path.exists():
        return 0, 0, 0
    good, offsets = [], [0]
    with open(path, "rb") as handle:
        for line in handle:
            try:
                record = json.loads(line)
                assert line.endswith(b"\n") and isinstance(record["frame"], int)
            except (ValueError, KeyError, TypeError, AssertionError):
                break
            good.append(record)
            offsets.append(offsets[-1] + len(line))
    if offline and good:
        shot = good[-1]["shot"]
        first = next(i for i in range(len(good)) if good[i]["shot"] == shot)
        if len(good) - first != good[-1].get("shot_frames", len(good) - first):
            good = good[:first]
    with open(path, "r+b") as handle:
        handle.truncate(offsets[len(good)])
    return len(good), (good[-1]["shot"] + 1 if good else 0), good[-1]["frame"] + 1 if good else 0


def video(input_path, out_dir, weights=None, mode: str = "offline", start_s=None, end_s=None,
          overlay: bool = False, minimap: bool = False, points_path=None, court: str = "fiba",
          keyframe_every: int = 25, fps: float = 25.0, progress: bool = True,
          backend: str = "auto", keyframe_voting: str = "unfollowed", registrar=None) -> dict:
    """Register ``input_path`` (video or image folder) into ``out_dir``; returns the summary.

    ``registrar``: the keyframe registrar of ``weights`` already loaded
    (:meth:`VideoRegistrar.load_registrar`, e.g. by a ``kalicalib batch`` worker), used
    instead of loading it; the outputs are the same."""
    court_spec = court_named(court)
    source = FrameSource(input_path, start_s, end_s, fps)
    points = read_points(points_path) if points_path else None
    config = VideoConfig(mode=mode, keyframe_every=keyframe_every, court=court_spec,
                         keyframe_voting=keyframe_voting)
    registrations = (VideoRegistrar.from_checkpoint(weights, config, backend=backend)
                     if registrar is None else VideoRegistrar(registrar, config))
    for note in (registrations.registrar.court_note, registrations.registrar.rescue_note):
        if note:
            print(f"note: {note}", file=sys.stderr)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{out_dir}: exists and is not a folder")
    with folder_lock(out_dir, "kalicalib video"):
        remove_stale_temporaries(out_dir)
        identity = {"input": str(Path(input_path).resolve()), "start_s": source.start_s,
                    "end_s": None if end_s is None else source.end_s, "mode": mode,
                    "keyframe_every": keyframe_every, "keyframe_voting": keyframe_voting,
                    "court": court,
                    "points": str(points_path) if points_path else None,
                    "weights": weights_identity(weights, "video")}
        cameras = out_dir / "cameras.jsonl"
        run_file = out_dir / "run.json"
        if run_file.exists() and load_json(run_file, "run file") != identity:
            cameras.unlink(missing_ok=True)  # other settings: start over
        write_json(run_file, identity)
        kept, next_shot, next_frame = _resume_point(cameras, mode == "offline")
        t0 = time.perf_counter()
        total = source.expected_frames
        bar = tqdm(total=total, initial=kept if total else 0, unit="frame", desc="video",
                   disable=not progress, dynamic_ncols=True)
        done = 0
        with open(cameras, "a") as handle:
            pending: list[str] = []
            for reg in registrations.run(source.frames(next_frame), _mask_points(points),
                                         first_shot=next_shot):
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
            raise InputError(f"{input_path}: no frame could be decoded"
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
    annotator = MinimapAnnotator(court=court)
    writer = VideoWriter(out_dir / ("overlay.mp4" if overlay else "minimap.mp4"), source.fps,
                         source.size if overlay else minimap_size(court, annotator.style),
                         preset="ultrafast")  # a preview: speed over file size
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
            writer.write(image)


def run(args) -> int:
    """``kalicalib video``: exit 0 when frames were registered (a truncated tail is
    reported, not an error), 2 on bad input."""
    summary = video(args.input, args.out, weights=args.weights, mode=args.mode,
                    start_s=args.start, end_s=args.end, overlay=args.overlay,
                    minimap=args.minimap, points_path=args.points, court=args.court,
                    keyframe_every=args.keyframe_every, fps=args.fps, progress=not args.quiet,
                    backend=args.backend, keyframe_voting=args.keyframe_voting)
    for item in summary["unreadable_frames"]:
        print(f"error: frame {item['frame']}: {item['error']}", file=sys.stderr)
    if summary["stopped"]:
        print(f"note: {args.input}: {summary['stopped']}; every decodable frame was processed",
              file=sys.stderr)
    counts = ", ".join(f"{n} {s}" for s, n in summary["sources"].items())
    print(f"{summary['frames']} frames, {summary['shots']} shots, {summary['cuts']} cuts "
          f"({counts}) at {summary['fps_this_run']} frames/s → {args.out}/")
    return 0
