"""``kalicalib predict``: register a batch of images into an output folder.

Writes ``OUT/predictions.json`` (EvalAI format, one entry per input in input order; an
errored item has ``"status": "error"`` and no ``P``, which the metric scores as missing),
``OUT/<stem>.json`` with the full registration, and with ``overlay`` ``OUT/<stem>.png``:
the court lines of the camera, inlier keypoints green, outliers red, unused ones grey (a
fallback is captioned with its reason and its rejected fit's inliers are orange). A
failure on one item is recorded and the batch goes on; a rerun into the same folder skips
the items already finished (and retries the errors) — "finished" means the same weights by
content (SHA-256), precision and decoder, and the same input file (path, size, modification
time). Decoding, the network and the post-processing of successive batches overlap
(:mod:`.pipeline`, :mod:`.predict_stages`).
"""

from __future__ import annotations

import contextlib
import glob
import json
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from ..challenge import camera_from_entry, camera_to_entry
from ..court import court_named
from ..errors import InputError, printable
from ..files import (IMAGE_SUFFIXES, file_sha256, folder_lock, natural_key, quoted,
                     remove_stale_temporaries, write_json)
from ..network.meta import weights_path
from ..registration import Registrar, RegistrationConfig
from ..registration.backends import resolved_precision
from ..registration.calibrate import CameraConfig, parse_principal_point
from .pipeline import pipelined
from .predict_stages import finish_batch, input_stamp, load_batch, read_batch, run_batch
from ..registration.search import SearchConfig

FLUSH_EVERY_S = 2.0  # how often a running batch rewrites predictions.json


def collect_inputs(inputs: list[str], notes: list[str] | None = None) -> list[Path]:
    """Expand image files, folders (their images, natural order) and globs, in order.

    A path that does not exist is kept (it becomes a per-item error), and so is a folder
    entry with an image suffix that is not a readable file (a broken link, a link to a
    folder). Other links and subfolders of an input folder are skipped, each named in
    ``notes``. A folder without images or a glob that matches nothing is an input error.
    """
    paths: list[Path] = []
    for text in inputs:
        path = Path(text)
        if path.is_dir():
            entries = sorted(path.iterdir(), key=natural_key)
            found = [p for p in entries if p.suffix.lower() in IMAGE_SUFFIXES]
            skipped = [f"{quoted(p.name)} ({_kind(p)})" for p in entries
                       if p not in found and (p.is_symlink() or p.is_dir())]
            if skipped and notes is not None:
                notes.append(f"{quoted(path)}: skipped {len(skipped)} entries that are not image "
                             f"files: {', '.join(skipped[:5])}" + (" …" if len(skipped) > 5 else ""))
            if not found:
                raise InputError(f"{quoted(path)}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            paths += found
        elif not path.exists() and not path.is_symlink() and glob.has_magic(text):
            found = sorted((Path(p) for p in glob.glob(text, recursive=True)
                            if Path(p).is_file() or Path(p).suffix.lower() in IMAGE_SUFFIXES),
                           key=natural_key)
            if not found:
                raise InputError(f"{quoted(text)}: the pattern matches no files")
            paths += found
        else:
            paths.append(path)
    if not paths:
        raise InputError("predict: no inputs given")
    return paths


def _check_outputs_spare_inputs(inputs: list[str], paths: list[Path], out_dir: Path,
                                overlay: bool) -> None:
    """InputError when an output would overwrite an input (an overlay ``<stem>.png`` over
    the image it was drawn from), or when overlays would land in an input folder, where the
    next run would read them as inputs."""
    out = out_dir.resolve()
    if overlay:
        for text in inputs:
            if Path(text).is_dir() and Path(text).resolve() == out:
                raise InputError(f"--out {quoted(out_dir)}: is an input folder; the overlays "
                                 "would be read as inputs by the next run (choose another "
                                 "--out)")
    given = {}
    for path in paths:
        with contextlib.suppress(OSError):
            given[path.resolve()] = path
    suffixes = (".json", ".png") if overlay else (".json",)
    for stem in unique_stems(paths):
        for suffix in suffixes:
            target = out / f"{stem}{suffix}"
            if target in given:
                raise InputError(f"--out {quoted(out_dir)}: {quoted(target.name)} would "
                                 f"overwrite the input {quoted(given[target])} (choose "
                                 "another --out)")


def _kind(path: Path) -> str:
    if path.is_symlink():
        return "link to a folder" if path.is_dir() else ("broken link" if not path.exists()
                                                         else "link")
    return "folder"


RESERVED_STEMS = frozenset({"predictions"})  # OUT/predictions.json is the batch's own


def unique_stems(paths: list[Path]) -> list[str]:
    """Output names: the file stems, made unique with ``-2``, ``-3`` … in input order.

    A name is never one that another input has as its own stem (``a/2.png``, ``b/2.png``,
    ``c/2-2.png`` → ``2``, ``2-3``, ``2-2``), so the same inputs always get the same names,
    nor a reserved one (``predictions.png`` → ``predictions-2``).
    """
    own = {path.stem for path in paths}
    taken: set[str] = set(RESERVED_STEMS)
    stems = []
    for path in paths:
        name, k = path.stem, 1
        while name in taken or (k > 1 and name in own):
            k += 1
            name = f"{path.stem}-{k}"
        taken.add(name)
        stems.append(name)
    return stems


@dataclass
class PredictSummary:
    """Counts of one ``predict`` run and where its outputs are."""

    out_dir: Path
    n: int = 0
    ok: int = 0
    fallback: int = 0
    error: int = 0
    skipped: int = 0
    errors: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def text(self) -> str:
        return (f"{self.n} images: {self.ok} ok, {self.fallback} fallback, {self.error} errors "
                f"({self.skipped} already done) → {quoted(self.out_dir / 'predictions.json')}")


def _finished(record_path: Path, source: Path, overlay_path: Path | None,
              weights_id: str | None) -> dict | None:
    """The saved record of a finished item (same input and weights, no error), else None."""
    if not record_path.is_file() or (overlay_path is not None and not overlay_path.is_file()):
        return None
    try:
        record = json.loads(record_path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict):
        return None
    done = (record.get("status") in ("ok", "fallback") and record.get("input") == str(source)
            and record.get("input_stamp") == input_stamp(source)
            and record.get("weights") == weights_id)
    return record if done and isinstance(record.get("camera"), dict) else None


def weights_argument(args):
    """``--weights`` as the jobs take it: None, one path, or a list (experts pooled)."""
    weights = getattr(args, "weights", None)
    if not weights:
        return None
    if getattr(args, "fast", False) or len(weights) == 1:
        return weights[0]
    return list(weights)


def weights_identity(weights, post: str) -> str:
    """``"sha256:<first 16 hex> (<post>)"``: what a rerun must match to reuse work (the
    weights' content, not their file name, and the post-processing, e.g. ``"argmax"``)."""
    if isinstance(weights, (list, tuple)):  # experts pooled: every file's content counts
        digests = "+".join(file_sha256(weights_path(w), "weights")[:16] for w in weights)
        return f"sha256:{digests} ({post})"
    return f"sha256:{file_sha256(weights_path(weights), 'weights')[:16]} ({post})"


def _entry(record: dict) -> dict:
    """The predictions.json entry of a per-item record."""
    if record.get("status") not in ("ok", "fallback"):
        return {"status": "error", "error": record.get("error", "")}
    camera = camera_from_entry(record["camera"], record.get("input", "record"))
    return {**camera_to_entry(camera), "status": record["status"]}


def predict(inputs: list[str], out_dir, weights=None, overlay: bool = False,
            backend: str | None = None, device: str = "cpu", batch_size: int = 4,
            registrar=None, progress: bool = True, decoder: str = "argmax",
            flush_every_s: float = FLUSH_EVERY_S, voting: bool = True,
            refine: bool = True, principal_point="auto", court: str = "fiba",
            second_opinion: bool = True, tta: bool = False, rescue: bool = True,
            precision: str | None = None, pipeline: bool = True, loaded=None,
            search: bool = True) -> PredictSummary:
    """Register every input image into ``out_dir``; see the module docstring.

    ``registrar`` (a :class:`~kalicalib.registration.Registrar`) overrides ``weights`` and
    ``decoder``, ``voting``, ``refine``, ``second_opinion`` and ``tta``
    (:class:`~kalicalib.registration.RegistrationConfig`'s ``voting``, ``refine_lines``,
    ``second_opinion_below`` — 0 when False — and ``mirror_average``; ``principal_point`` is
    :class:`~kalicalib.registration.calibrate.CameraConfig`'s); it is loaded only when some
    item still needs work. ``rescue``: an adapted model's starting weights also register the
    images it falls back on or is unsure of (:class:`~kalicalib.registration.Registrar`). ``court``
    (``fiba``, ``nba``, ``ncaa``) is the court registered: cameras, homographies and
    overlays are in its frame. ``predictions.json`` is
    rewritten every ``flush_every_s`` seconds and at the end (also when interrupted), so a
    killed batch leaves its finished items usable; the output folder is locked meanwhile.
    ``loaded``: the network of ``weights`` already loaded (:func:`load_registrar`, e.g. by a
    ``kalicalib batch`` worker), used instead of loading it; outputs and the rerun identity
    are the same.

    ``backend`` and ``precision``: the network's runtime
    (:func:`~kalicalib.registration.backends.load_backend`; by default onnxruntime, int8
    when its check passed, for a checkpoint on CPU). ``pipeline``: decoding, the network and
    the post-processing of successive batches of ``batch_size`` images overlap (threads);
    the outputs are the same as one stage after another.
    ``weights`` may be a list (the first registers, the others are pooled experts);
    ``search``: the likelihood chooser and its global search (``--no-search``).
    """
    if batch_size < 1:
        raise InputError(f"--batch-size: must be ≥ 1, got {batch_size}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{quoted(out_dir)}: exists and is not a folder")
    court_spec = court_named(court)
    notes: list[str] = []
    paths = collect_inputs(inputs, notes)
    _check_outputs_spare_inputs(inputs, paths, out_dir, overlay)
    with folder_lock(out_dir, "kalicalib predict"):
        remove_stale_temporaries(out_dir)  # of writes a killed run left; none can be ours
        config = RegistrationConfig(decoder=decoder, voting=voting, refine_lines=refine,
                                    camera=CameraConfig(principal_point=principal_point),
                                    mirror_average=tta,
                                    search=SearchConfig(enabled=search),
                                    **({} if second_opinion else {"second_opinion_below": 0.0}))
        summary = _predict(paths, out_dir, weights, overlay, backend, device, batch_size,
                           registrar, progress, config, flush_every_s, court_spec, rescue,
                           precision, pipeline, loaded)
    summary.notes = notes + summary.notes
    return summary


def _predict(paths, out_dir, weights, overlay, backend, device, batch_size, registrar,
             progress, config, flush_every_s, court, rescue=True, precision=None,
             pipeline=True, loaded=None) -> PredictSummary:
    stems = unique_stems(paths)
    summary = PredictSummary(out_dir, n=len(paths))
    records: list[dict | None] = [None] * len(paths)
    pp = config.camera.principal_point
    post = ", ".join([config.decoder] + [name for name, on in (
        ("voting", config.voting), ("refine", config.refine_lines)) if on]
        + [f"principal point {pp if isinstance(pp, str) else ','.join(map(str, pp))}"]
        + ([f"court {court.name}"] if court.name != "fiba" else [])
        + ([] if rescue else ["no rescue"])
        + ([] if config.search.enabled else ["no search"]))
    first = weights[0] if isinstance(weights, (list, tuple)) else weights
    if registrar is None and resolved_precision(weights_path(first), backend, device,
                                                precision) == "int8":
        post += ", int8"  # the int8 model where its check passed (else fp32, said so)
    weights_id = None if registrar is not None else weights_identity(weights, post)
    todo = []
    for i, (path, stem) in enumerate(zip(paths, stems)):
        png = out_dir / f"{stem}.png" if overlay else None
        records[i] = _finished(out_dir / f"{stem}.json", path, png, weights_id)
        if records[i] is None:
            todo.append(i)
    summary.skipped = len(paths) - len(todo)
    if todo and registrar is None:
        if loaded is not None:  # as from_checkpoint below would load it
            registrar = loaded.with_config(config).for_court(court)
            if not rescue:
                registrar.rescue, registrar.rescue_note = None, None
        else:
            registrar = Registrar.from_checkpoint(weights, device=device, backend=backend,
                                                  config=config, court=court, rescue=rescue,
                                                  precision=precision)
        summary.notes += [n for n in (registrar.court_note, registrar.rescue_note) if n]
    bar = tqdm(total=len(todo), desc="predict", unit="img", disable=not progress)
    flushed = [time.monotonic()]
    chunks = [todo[start:start + batch_size] for start in range(0, len(todo), batch_size)]

    def done(chunk, results):
        for i, record in zip(chunk, results):
            records[i] = record
        bar.update(len(chunk))
        if time.monotonic() - flushed[0] >= flush_every_s:
            _write_predictions(out_dir, records)
            flushed[0] = time.monotonic()

    try:
        if pipeline:
            pipelined(chunks,
                      lambda chunk: (chunk, load_batch(registrar, [paths[i] for i in chunk],
                                                        [out_dir / stems[i] for i in chunk])),
                      lambda item: (item[0], read_batch(registrar, item[1])),
                      lambda item: done(item[0], finish_batch(registrar, item[1], overlay,
                                                               weights_id)))
        else:
            for chunk in chunks:
                done(chunk, run_batch(registrar, [paths[i] for i in chunk],
                                       [out_dir / stems[i] for i in chunk], overlay, weights_id))
    finally:  # also when interrupted: the per-item files let a rerun go on from here
        bar.close()
        _write_predictions(out_dir, records)
    for path, record in zip(paths, records):
        status = record.get("status")
        if status == "ok":
            summary.ok += 1
        elif status == "fallback":
            summary.fallback += 1
        else:
            summary.error += 1
            message = str(record.get("error", ""))
            summary.errors.append(message if message.startswith(quoted(path))
                                  else f"{quoted(path)}: {message}")
    return summary


def load_registrar(weights=None, device: str = "cpu", backend: str | None = None,
                   precision: str | None = None) -> Registrar:
    """The network :func:`predict` loads for ``weights`` (its own court, the rescue it
    names): load it once and hand it to many calls as ``loaded`` (with the same
    ``backend`` and ``precision``, so that the rerun identity matches)."""
    return Registrar.from_checkpoint(weights, device=device, backend=backend,
                                     precision=precision)


def _write_predictions(out_dir: Path, records: list[dict | None]) -> None:
    entries = [_entry(r) if r is not None else {"status": "pending"} for r in records]
    write_json(out_dir / "predictions.json", entries)


def run(args) -> int:
    """``kalicalib predict``: exit 0 when at least one image was registered (ok or
    fallback), 2 when none was; SIGTERM, like Ctrl-C, still writes predictions.json."""
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        summary = predict(args.inputs, args.out, weights=weights_argument(args),
                          overlay=args.overlay,
                          backend=args.backend, device=args.device, batch_size=args.batch_size,
                          precision=args.precision, pipeline=not args.no_pipeline,
                          progress=not args.quiet, decoder=args.decoder,
                          voting=not args.no_voting, refine=not args.no_refine,
                          second_opinion=not args.no_second_opinion, tta=args.tta,
                          rescue=not args.no_rescue,
                          principal_point=parse_principal_point(args.principal_point),
                          court=args.court, search=not args.no_search)
    finally:
        signal.signal(signal.SIGTERM, previous)
    for line in summary.notes:
        print(f"note: {printable(line)}", file=sys.stderr)
    for line in summary.errors:
        print(f"error: {printable(line)}", file=sys.stderr)
    print(printable(summary.text()))
    return 0 if summary.ok + summary.fallback > 0 else 2


def _interrupt(signum, frame):
    raise KeyboardInterrupt
