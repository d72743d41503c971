"""``kalicalib adapt``: self-training on a user's own unlabelled footage.

    OUT/frames/NNNNN.jpg   the sampled frames (kept for every round and for a resumed run)
    OUT/frames.json        where each came from (input path, frame index)
    OUT/rounds/K/          round K's training run (resumable per epoch) and its model.pt
    OUT/blended.pt         the last round's weights blended with the starting ones (--blend)
    OUT/state.json         the finished rounds: frames seen and kept, evidence, seconds
    OUT/model.pt           the adapted model (release format), written last; it names its
                           starting weights, which also register the images it falls
                           back on or is unsure of
    OUT/report.json, OUT/report.png

Each round labels every sampled frame with the current model, keeps the labels the image's
evidence confirms (:mod:`kalicalib.adapt.pseudo`) and fine-tunes on them
(:mod:`kalicalib.adapt.finetune`); the next round re-labels with the improved model. A
frame of a video (a video file or a folder of consecutive frames,
:func:`~kalicalib.adapt.inputs.is_sequence_folder`) is labelled by the video registrar over
the whole video and sampled by view (:mod:`kalicalib.adapt.video`); an image by its own
single-frame registration. A rerun into the same folder continues after the last finished
round.
"""

from __future__ import annotations

import glob
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..adapt.finetune import (FinetuneConfig, LabelledFrames, blend_weights, images_per_second,
                              run_round)
from ..adapt.inputs import Sampling, is_sequence_folder, is_video, sample_frames
from ..adapt.pseudo import (PseudoLabelConfig, Verdict, judge, judge_tracked,
                            neighbour_agreement)
from ..adapt.report import evidence_summary, label_sources
from ..adapt.video import register_video, spread_by_view
from ..challenge import camera_from_entry, camera_to_entry, read_ground_truth
from ..court import court_named
from ..datasets.zoom import ZoomConfig
from ..errors import InputError
from ..files import (IMAGE_SUFFIXES, folder_lock, input_stamp, load_json, make_folder,
                     natural_key, quoted, read_image, write_image, write_json)
from ..metric import per_image_errors_cm
from ..network.meta import weights_path, weights_reference
from ..network.weights import read_state_dict, with_meta
from ..registration import Registrar
from ..review.corrections import is_corrections_file, labelled_frames
from ..video.io import FrameSource
from ..video.registrar import VideoConfig, VideoRegistrar
from ..viz.plots import plot_adaptation
from .predict import collect_inputs, weights_identity

MIN_KEPT = 20  # fewer confirmed frames teach nothing but the few
NEIGHBOUR_FRAMES = 5  # video samples this close are compared (a camera moves little)
TRAIN_EFFICIENCY = 0.75  # share of the probe's speed a round reaches (data loading,
# augmentation and replay rendering share the cores: measured 1.5 of 1.8 images/s on 2)
CHECK_FRAMES = 100  # the model after the last round is judged on this many frames
MAX_BUDGET_MINUTES = 7 * 24 * 60.0  # a week

def adapt(inputs: list[str], out_dir, weights=None, court: str = "fiba", labels=None,
          rounds: int = 2, budget_minutes: float = 15.0, max_frames: int = 500,
          device: str = "cpu", progress: bool = True, precision: str | None = None,
          pseudo: PseudoLabelConfig = PseudoLabelConfig(),
          finetune: FinetuneConfig = FinetuneConfig()) -> dict:
    """Adapt ``weights`` (default: the bundled model) to ``inputs``; returns the report."""
    started = time.perf_counter()
    if not (math.isfinite(budget_minutes) and 0 < budget_minutes <= MAX_BUDGET_MINUTES):
        raise InputError(f"--budget-minutes: expected minutes in (0, {MAX_BUDGET_MINUTES:g}], "
                         f"got {budget_minutes!r}")
    path = weights_path(weights)
    if path.suffix.lower() == ".onnx":
        raise InputError(f"{quoted(path)}: adapt fine-tunes a .pt checkpoint, not an ONNX "
                         "export")
    court_named(court)
    meta = read_state_dict(path, "weights")["meta"]
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{quoted(out_dir)}: exists and is not a folder")
    videos, images = _split_inputs(inputs)
    identity = {"inputs": [str(Path(i).resolve()) for i in inputs],
                "weights": weights_identity(weights, "adapt"), "court": court,
                "labels": str(Path(labels).resolve()) if labels else None, "rounds": rounds,
                "max_frames": max_frames}
    if finetune.zoom.share:  # absent when off, so that earlier runs still resume
        identity["zoom_share"] = finetune.zoom.share
    # the files behind the inputs, by path, size and time: a folder given more images, a
    # video replaced, is another adaptation
    identity["inputs_stamp"] = input_stamp([p.resolve() for p in _stamped(videos + images)])
    with folder_lock(out_dir, "kalicalib adapt"):
        run_file = out_dir / "run.json"
        if run_file.exists():
            _check_same_run(load_json(run_file, "run file"), identity, out_dir)
        write_json(run_file, identity)
        frames, passes = _sampled_frames(videos, images, out_dir, max_frames, progress, path,
                                         court, (device, precision))
        exact = _exact_labels(labels, out_dir / "labels", court) if labels else []
        state_file = out_dir / "state.json"
        state = load_json(state_file, "state") if state_file.exists() else {"rounds": []}
        state.setdefault("sampling_s", time.perf_counter() - started)
        spent = sum(r["seconds"] for r in state["rounds"]) + state["sampling_s"]
        budget_s = 60.0 * budget_minutes
        current = out_dir / state["rounds"][-1]["model"] if state["rounds"] else path
        speed = None  # training images/s on this device, probed once
        stopped, sources = None, None
        checked = list(range(0, len(frames), max(1, len(frames) // CHECK_FRAMES)))[:CHECK_FRAMES]
        for k in range(len(state["rounds"]), rounds):
            t0 = time.perf_counter()
            cached = passes if current == path else {}  # sampling's pass, same weights
            labelling = _label(current, out_dir, frames, court, pseudo, (device, precision),
                               progress, f"round {k + 1}", cached)
            sources = label_sources(frames, labelling)
            kept = [f for f, v in zip(frames, labelling) if v["kept"]]
            if len(kept) + len(exact) < MIN_KEPT:
                raise InputError(
                    f"adapt: {len(kept)} of {len(frames)} frames passed the pseudo-label "
                    f"check (need {MIN_KEPT}); try more footage, frames that show more of the "
                    "court lines, or --labels with a few exactly labelled frames")
            items = [(out_dir / f["file"], camera_from_entry(v["camera"], f["file"]))
                     for f, v in zip(frames, labelling) if v["kept"]] + exact
            label_s = time.perf_counter() - t0
            # this and every later round label all frames, the check CHECK_FRAMES of them
            # (a video pass for every video: the one sampling lent this round counts too)
            ahead_s = label_s + (passes.get("seconds", 0.0) if cached else 0.0)
            left = budget_s - spent - label_s - ahead_s * (
                rounds - k - 1 + (1.0 if any(f.get("label") == "video" for f in frames)
                                  else min(1.0, CHECK_FRAMES / len(frames))))
            pending = state.get("pending") or {}
            if pending.get("round") == k + 1:  # a round a kill cut short: its plan again,
                images = int(pending["training_images"])  # so that it resumes, not restarts
            else:
                speed = speed or images_per_second(meta, finetune.batch_size, device)
                images = int(min(max(0.0, left / (rounds - k)) * TRAIN_EFFICIENCY * speed,
                                 1e12))
            row = {"round": k + 1, "frames": len(frames), "kept": len(kept),
                   "exact_labels": len(exact), "evidence_before": evidence_summary(labelling),
                   # the same on the frames the final check judges: like with like
                   "evidence_before_checked": evidence_summary([labelling[i] for i in checked]),
                   "training_images": images, "labelling_s": round(label_s, 1),
                   "sources": sources}
            if images < finetune.min_images:
                stopped = f"round {k + 1}: the budget left time for {images} training images"
                break
            state["pending"] = {"round": k + 1, "training_images": images}
            write_json(state_file, state)
            current = run_round(meta, current, LabelledFrames(items, court_named(court)),
                                out_dir / "rounds" / str(k + 1), images, seed=1000 + k,
                                config=finetune, device=device, progress=progress)
            row["model"] = str(current.relative_to(out_dir))
            row["seconds"] = round(time.perf_counter() - t0, 1)
            spent += row["seconds"]
            state["rounds"].append(row)
            state.pop("pending", None)
            write_json(state_file, state)
        if current == path:
            why = f" ({stopped}, fewer than {finetune.min_images})" if stopped else ""
            raise InputError(f"adapt: the budget of {budget_minutes:g} minutes left no time to "
                             f"train{why}; raise --budget-minutes or lower --max-frames")
        t0 = time.perf_counter()
        if finetune.blend < 1:  # not in the run's identity: a rerun may blend otherwise
            current = blend_weights(path, current, out_dir / "blended.pt", finetune.blend)
        # the release names its start, which registers the images it is unsure of; the
        # check and the labelled error measure it so
        tmp = with_meta(current, out_dir / "model.pt.tmp", {"rescue": weights_reference(path)})
        check = [frames[i] for i in checked]
        final = _label(tmp, out_dir, check, court, pseudo, (device, precision), progress,
                       "check")
        report = {**identity, "blend": finetune.blend, "budget_minutes": budget_minutes,
                  "frames": len(frames),
                  # per input: label source, frames registered, kept, why not (last labelling)
                  "sources": sources or state["rounds"][-1].get("sources"),
                  "rounds": state["rounds"], "stopped": stopped, "check_frames": len(check),
                  "check_sources": label_sources(check, final),
                  "evidence_after": evidence_summary(final),
                  "kept_after": int(sum(v["kept"] for v in final)),
                  "seconds": round(spent + time.perf_counter() - t0, 1)}
        if exact:
            report["labelled_error_cm"] = {
                "before": _labelled_error(path, exact, (device, precision), court),
                "after": _labelled_error(tmp, exact, (device, precision), court)}
        tmp.replace(out_dir / "model.pt")
        write_json(out_dir / "report.json", report)
        plot_adaptation(report, out_dir / "report.png")
    return report


def _check_same_run(saved, identity: dict, out_dir: Path) -> None:
    """InputError unless ``saved`` (OUT/run.json) is the adaptation ``identity`` describes
    (a run.json written before inputs were stamped is checked on the rest)."""
    if isinstance(saved, dict) and "inputs_stamp" not in saved:
        identity = {k: v for k, v in identity.items() if k != "inputs_stamp"}
    if saved == identity:
        return
    if isinstance(saved, dict) and {k: v for k, v in saved.items() if k != "inputs_stamp"} == \
            {k: v for k, v in identity.items() if k != "inputs_stamp"}:
        raise InputError(f"{quoted(out_dir)}: holds an adaptation of other input files (an "
                         "input was added, removed, replaced or edited since); choose another "
                         "--out")
    raise InputError(f"{quoted(out_dir)}: holds an adaptation with other inputs or settings; "
                     "choose another --out")


def _sampled_frames(videos: list[Path], images: list[Path], out_dir: Path, max_frames: int,
                    progress: bool, weights: Path, court: str, runtime: tuple
                    ) -> tuple[list[dict], dict]:
    """The sampled frames, written once to OUT/frames/ (a rerun reads them back), and when
    sampled now, the video registrar's pass over each video with ``weights`` (group →
    frame → TrackedFrame, and its "seconds").

    Images: every ``stride``-th, near-duplicates skipped (:func:`sample_frames`). Videos:
    each registered whole, then its share of ``max_frames`` (its frames / ``stride``) spread
    over its shots and views (:func:`~kalicalib.adapt.video.spread_by_view`)."""
    index = out_dir / "frames.json"
    if index.exists():
        return load_json(index, "frames index")["frames"], {}
    make_folder(out_dir / "frames")
    stats, frames, passes, videos_seen = Sampling(), [], {}, []
    sources = [FrameSource(v) for v in videos]  # an unreadable video: one-line error first
    total = len(images) + sum(v.expected_frames or 1 for v in sources)
    stride = max(1, math.ceil(total / max(1, max_frames)))

    def keep(image, key, group, number, label, shot=None):
        name = f"frames/{len(frames):05d}.jpg"
        write_image(out_dir / name, image)
        frames.append({"file": name, "key": key, "group": group, "index": number,
                       "size": list(image.shape[1::-1]), "label": label,
                       **({} if shot is None else {"shot": shot})})

    chosen = images[::stride]
    for frame in tqdm(sample_frames([], chosen, len(chosen), stats=stats), desc="sampling",
                      unit="frame", disable=not progress):
        keep(frame.image, frame.key, frame.group, frame.index, "single frame")
    registrar = _video_registrar(weights, court, runtime) if sources else None
    t0 = time.perf_counter()
    for source in sources:
        group = str(source.path)
        tracked, decoded = register_video(registrar, source.path, progress, "sampling")
        stats.frames_seen += len(tracked)
        quota = min(max_frames - len(frames), math.ceil(len(tracked) / stride))
        picked = set(spread_by_view(tracked, max(0, quota)))
        for frame in decoded.frames():
            if frame.index > max(picked, default=-1):
                break
            if frame.index in picked:
                keep(frame.image, f"{group}#{frame.index}", group, frame.index, "video",
                     tracked[frame.index].shot)
        passes[group] = tracked
        stats.near_duplicates += max(0, quota - len(picked))
        videos_seen.append({"input": group, "frames": len(tracked), "sampled": len(picked),
                            "shots": len({t.shot for t in tracked.values()}),
                            "with_camera": sum(t.source != "fallback" for t in tracked.values())})
        for problem in ([decoded.stopped] if decoded.stopped else []) + [
                f"frame {s['frame']}: {s['error']}" for s in decoded.skipped]:
            stats.unreadable.append({"input": group, "error": problem})
    passes["seconds"] = time.perf_counter() - t0
    if not frames:
        raise InputError("adapt: no readable frame in the inputs")
    write_json(index, {"frames": frames, "seen": stats.frames_seen, "videos": videos_seen,
                       "near_duplicates": stats.near_duplicates, "unreadable": stats.unreadable})
    return frames, passes


def _stamped(paths: list[Path]) -> list[Path]:
    """The files behind ``paths``: a sequence folder by its images."""
    return [q for p in paths for q in (
        sorted((f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)
        if p.is_dir() else [p])]


def _split_inputs(inputs: list[str]) -> tuple[list[Path], list[Path]]:
    """(videos, image files) of the command line (folders and globs expanded as ``predict``
    expands them; a folder holding videos gives its videos; a folder of consecutive frames
    is a video, :func:`~kalicalib.adapt.inputs.is_sequence_folder`)."""
    videos, others = [], []
    for text in inputs:
        path = Path(text)
        if not path.exists() and not glob.has_magic(text):
            raise InputError(f"{quoted(path)}: not found")
        if path.is_file() and is_video(path):
            videos.append(path)
        elif path.is_dir() and any(is_video(p) for p in path.iterdir()):
            videos += sorted(p for p in path.iterdir() if is_video(p))
        elif path.is_dir() and is_sequence_folder(path):
            videos.append(path)
        else:
            others.append(text)
    return videos, collect_inputs(others) if others else []


def _registrar(weights: Path, court: str, runtime: tuple) -> Registrar:
    device, precision = runtime  # the network's: int8 by default where it pays on CPU
    return Registrar.from_checkpoint(weights, device=device, court=court, precision=precision)


def _video_registrar(weights: Path, court: str, runtime: tuple) -> VideoRegistrar:
    """The registrar of ``kalicalib video``, with its defaults."""
    device, precision = runtime
    return VideoRegistrar.from_checkpoint(weights, VideoConfig(court=court_named(court)),
                                          device=device, precision=precision)


def _label(weights: Path, out_dir: Path, frames: list[dict], court: str,
           pseudo: PseudoLabelConfig, runtime: tuple, progress: bool, desc: str,
           passes: dict | None = None) -> list[dict]:
    """Label and judge every frame: a video frame by the video registrar's pass over its
    video (``passes``: one already made with ``weights``), confirmed by its own lines; an
    image by its own registration, which a video sample of a single-frame run (an earlier
    ``frames.json``) must also agree with its kept neighbours (within NEIGHBOUR_FRAMES)."""
    out: list = [None] * len(frames)
    singles = [i for i, f in enumerate(frames) if f.get("label") != "video"]
    if singles:
        registrar = _registrar(weights, court, runtime)
        for i in tqdm(singles, desc=f"{desc}: labelling", unit="frame", disable=not progress):
            image = read_image(out_dir / frames[i]["file"])
            reg = registrar.register(image)
            verdict = judge(reg, image, pseudo, registrar.grid.court)
            out[i] = {**verdict.as_dict(), "registered": bool(reg.ok),
                      "camera": camera_to_entry(reg.camera), "P": reg.camera.P}
        for i in singles:
            frame, v = frames[i], out[i]
            near = [out[j]["P"] for j in singles if out[j]["kept"] and j != i
                    and frames[j]["group"] == frame["group"] and frames[j]["index"] != 0
                    and abs(frames[j]["index"] - frame["index"]) <= NEIGHBOUR_FRAMES]
            if v["kept"] and not neighbour_agreement(v["P"], near, frame["size"], pseudo):
                v.update(kept=False, reason="disagrees with its neighbouring frames")
        for i in singles:
            out[i].pop("P")
    groups: dict[str, list[int]] = {}
    for i, f in enumerate(frames):
        if f.get("label") == "video":
            groups.setdefault(f["group"], []).append(i)
    video_registrar = None
    for group, idx in groups.items():
        tracked = (passes or {}).get(group)
        if tracked is None:
            video_registrar = video_registrar or _video_registrar(weights, court, runtime)
            tracked, _ = register_video(video_registrar, Path(group), progress, f"{desc}: video")
        for i in tqdm(idx, desc=f"{desc}: checking", unit="frame", disable=not progress):
            t = tracked.get(frames[i]["index"])
            if t is None:
                verdict = Verdict(False, "not decoded from the video", 0.0, 0.0, 0)
            else:
                verdict = judge_tracked(t, read_image(out_dir / frames[i]["file"]), pseudo,
                                        court_named(court))
            out[i] = {**verdict.as_dict(), "registered": t is not None and t.source != "fallback",
                      "camera": camera_to_entry(t.camera) if t is not None else None,
                      "source": t.source if t is not None else None}
    return out


def _exact_labels(labels, frames_dir, court: str = "fiba") -> list[tuple[Path, object]]:
    """(image, camera) pairs of a ground-truth file and the images beside it (``images/``
    or the file's folder, natural order), as ``kalicalib render`` writes them; or of a
    ``corrections.json`` of ``kalicalib review`` (a video's corrected frames are decoded
    into ``frames_dir``)."""
    labels = Path(labels)
    if labels.suffix == ".json" and is_corrections_file(load_json(labels, "labels file")):
        return labelled_frames(labels, frames_dir, court)
    _, cameras = read_ground_truth(labels)
    folder = labels.parent / "images" if (labels.parent / "images").is_dir() else labels.parent
    images = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                    key=natural_key)
    if len(images) != len(cameras):
        raise InputError(f"{quoted(labels)}: {len(cameras)} cameras but {len(images)} images "
                         f"in {quoted(folder)}")
    return list(zip(images, cameras))


def _labelled_error(weights: Path, exact: list, runtime: tuple, court: str) -> dict:
    registrar = _registrar(weights, court, runtime)
    errors = []
    for image_path, camera in exact:
        reg = registrar.register(read_image(image_path))
        size = camera.image_size
        errors.append(float(per_image_errors_cm(reg.camera.P[None], camera.P[None], *size)[0]))
    return {"mean_cm": round(float(np.mean(errors)), 2),
            "median_cm": round(float(np.median(errors)), 2), "frames": len(errors)}


def run(args) -> int:
    """``kalicalib adapt``: exit 0 with a model, 2 on bad input or too few confirmed frames."""
    report = adapt(args.inputs, args.out, weights=args.weights, court=args.court,
                   labels=args.labels, rounds=args.rounds, budget_minutes=args.budget_minutes,
                   max_frames=args.max_frames, device=args.device, progress=not args.quiet,
                   precision=args.precision,
                   finetune=FinetuneConfig(zoom=ZoomConfig(share=args.zoom_share),
                                           blend=FinetuneConfig.blend if args.blend is None
                                           else args.blend))
    kept = " → ".join(str(r["kept"]) for r in report["rounds"])
    print(f"adapted on {report['frames']} frames in {len(report['rounds'])} rounds (kept "
          f"{kept} per round; after: {report['kept_after']} of "
          f"{report['check_frames']} checked) → {quoted(Path(args.out) / 'model.pt')}"
          + (f"; stopped early: {report['stopped']}" if report["stopped"] else ""))
    return 0
