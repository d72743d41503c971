"""``kalicalib render``: synthetic frames + challenge ground truth (+ Kaggle instants) on disk.

    <out>/images/0.png, 1.png, …      the frames, in ground-truth order
    <out>/ground_truth.json            challenge ground-truth format (kalicalib.challenge)
    <out>/frames.json                  per image: source index, instant, camera, raw→view map
    <out>/failures.json                frames / instants that could not be rendered (if any)
    <out>/instants/                    with ``write_instants``: the Kaggle layout

With ``--sequence N``: broadcast videos instead (:mod:`kalicalib.synthetic.sequence`),

    <out>/seq_000/sequence.mp4         H.264 video, one shot after another
    <out>/seq_000/ground_truth.json    challenge format, one camera per frame
    <out>/seq_000/sequence.json        fps, size, cuts, per-frame time, shot and camera
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from tqdm import tqdm

from ..challenge import CHALLENGE_SIZE, read_ground_truth, write_ground_truth
from ..court import court_named
from ..errors import InputError, KalicalibError, printable
from ..files import MAX_IMAGE_PIXELS, input_stamp, load_json, quoted, write_image, write_json
from ..synthetic import AppearanceConfig, PoseConfig, PosePool, SyntheticRenderer
from ..synthetic.instants import crop_entry, write_instants
from ..synthetic.sequence import SequenceConfig, write_sequence


def _zoom_range(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--rezoom: expected LO,HI such as 0.8,1.25, got {text!r}") from None
    if not 0 < lo <= hi:
        raise InputError(f"--rezoom: need 0 < LO <= HI, got {text!r}")
    return lo, hi


def renderer_for(poses_path=None, random_frames: int | None = None, seed: int = 0,
                 size: tuple[int, int] = CHALLENGE_SIZE, distortion: bool = True, repeat: int = 1,
                 flip: bool = False, rezoom: str | None = None, families: str = "train",
                 court: str = "fiba") -> tuple[SyntheticRenderer, int]:
    """The renderer and frame count of ``kalicalib render``'s options.

    ``poses_path``: a challenge ground-truth JSON, rendered ``repeat`` times over (with
    ``flip`` / ``rezoom`` each copy differs); otherwise ``random_frames`` sampled poses.
    ``families``: the appearance families (``train``, ``holdout``, ``harsh``); ``court``: the
    court drawn (``fiba``, ``nba``, ``ncaa``), the poses' cameras moved to face its centre.
    """
    spec = court_named(court)
    appearance = AppearanceConfig(lens_distortion=distortion, families=families)
    if poses_path is None:
        if random_frames is None or random_frames < 1:
            raise InputError(f"--random: need at least 1 frame, got {random_frames}")
        if flip or rezoom or repeat != 1:
            raise InputError("--flip, --rezoom and --repeat apply to --poses only")
        return SyntheticRenderer(seed=seed, size=size, appearance=appearance,
                                 court=spec), random_frames
    if repeat < 1:
        raise InputError(f"--repeat: need at least 1, got {repeat}")
    lens = appearance.lens_distortion_probability if distortion else 0.0
    pool = PosePool.from_file(poses_path, size=size, seed=seed, flip=flip,
                              rezoom=_zoom_range(rezoom), config=PoseConfig(lens_probability=lens),
                              court=spec)
    renderer = SyntheticRenderer(seed=seed, size=size, poses=pool, appearance=appearance,
                                 court=spec)
    return renderer, repeat * len(pool)


FLUSH_EVERY_S = 2.0  # how often a running render rewrites ground_truth.json and frames.json
MAX_SIDE_PX = 8192  # --size: each side at most this, the frame at most MAX_IMAGE_PIXELS


def render_dataset(out_dir: str | Path, renderer: SyntheticRenderer, n_frames: int,
                   instants: bool = False, epoch: int = 0, progress: bool = True,
                   identity: dict | None = None, flush_every_s: float = FLUSH_EVERY_S) -> dict:
    """Render frames ``0 … n_frames - 1`` of ``renderer`` into ``out_dir``; returns a summary.

    A frame that fails is recorded in ``failures.json`` and skipped, so image ``k`` is always
    the ``k``-th entry of the ground truth. ``ground_truth.json`` and ``frames.json`` are
    rewritten every ``flush_every_s`` seconds and when the render stops (also when it is
    interrupted), so a partial folder is a usable dataset of the frames finished. With
    ``identity`` (the settings, written to ``render.json``) a rerun with the same settings
    continues after the frames already written.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{quoted(out_dir)}: exists and is not a folder")
    cameras, records, failures = _finished_frames(out_dir, identity, epoch, n_frames)
    start = 1 + max([r["index"] for r in records] + [f["index"] for f in failures], default=-1)
    if identity is not None:
        write_json(out_dir / "render.json", {**identity, "epoch": epoch, "frames": n_frames})
    flushed = time.monotonic()
    try:
        for i in tqdm(range(start, n_frames), desc="render", unit="frame",
                      disable=not progress, initial=start, total=n_frames):
            try:
                result = renderer.frame(i, epoch)
            except KalicalibError as exc:
                failures.append({"index": i, "error": str(exc)})
                continue
            view = result.info["view"]
            name = f"images/{len(cameras)}.png"
            write_image(out_dir / name, result.image)
            cameras.append(result.camera)
            records.append({"image": name, "index": i, "court": renderer.court.name,
                            "instant": view.instant,
                            "camera": view.camera_index, "raw_to_view": crop_entry(view)})
            if time.monotonic() - flushed >= flush_every_s:
                _write_index(out_dir, cameras, records, failures, renderer.size)
                flushed = time.monotonic()
    finally:  # also when interrupted: the frames finished so far make a usable dataset
        _write_index(out_dir, cameras, records, failures, renderer.size)
    if not cameras:
        raise KalicalibError(f"{quoted(out_dir)}: no frame could be rendered "
                             f"({failures[0]['error']})")
    if instants:
        write_instants(out_dir / "instants", renderer, n_frames, epoch, progress, failures)
        if failures:
            write_json(out_dir / "failures.json", failures)
    return {"frames": len(cameras), "failures": len(failures), "out": str(out_dir),
            **({"resumed_from": start} if start else {})}


def _write_index(out_dir: Path, cameras, records, failures, size) -> None:
    """ground_truth.json, frames.json and failures.json of the frames finished so far."""
    if cameras:
        write_ground_truth(out_dir / "ground_truth.json", cameras, size)
        write_json(out_dir / "frames.json", records)
    if failures:
        write_json(out_dir / "failures.json", failures)


def _finished_frames(out_dir: Path, identity: dict | None, epoch: int, n_frames: int
                     ) -> tuple[list, list, list]:
    """(cameras, frame records, failures) a run with the same settings left in ``out_dir``
    (every image present, ground truth and records agreeing); else nothing to continue."""
    nothing = [], [], []
    settings = out_dir / "render.json"
    if identity is None or not settings.is_file():
        return nothing
    try:
        if load_json(settings, "render settings") != {**identity, "epoch": epoch,
                                                       "frames": n_frames}:
            return nothing
        records = load_json(out_dir / "frames.json", "frame records")
        _, cameras = read_ground_truth(out_dir / "ground_truth.json")
        failures = (load_json(out_dir / "failures.json", "failures")
                    if (out_dir / "failures.json").is_file() else [])
    except KalicalibError:
        return nothing
    ok = (isinstance(records, list) and len(records) == len(cameras)
          and isinstance(failures, list)
          and all(isinstance(r, dict) and r.get("image") == f"images/{k}.png"
                  and isinstance(r.get("index"), int) and (out_dir / r["image"]).is_file()
                  for k, r in enumerate(records))
          and all(isinstance(f, dict) and isinstance(f.get("index"), int) for f in failures))
    done = sorted([r["index"] for r in records] + [f["index"] for f in failures]) if ok else []
    if not ok or done != list(range(len(done))):  # a prefix of the frames, each once
        return nothing
    return cameras, records, failures


def parse_size(text: str) -> tuple[int, int]:
    """``"960x540"`` → (960, 540); 16–8192 px each way, at most
    :data:`~kalicalib.files.MAX_IMAGE_PIXELS` pixels."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WIDTHxHEIGHT such as 960x540, got {text!r}") from None
    if not (16 <= w <= MAX_SIDE_PX and 16 <= h <= MAX_SIDE_PX and w * h <= MAX_IMAGE_PIXELS):
        raise InputError(f"--size: width and height must lie in 16–{MAX_SIDE_PX} px and the "
                         f"frame hold at most {MAX_IMAGE_PIXELS / 1e6:g} million pixels, got "
                         f"{text!r}")
    return w, h


def sequence_config(frames: int | None = None, shots: int | None = None,
                    fps: int | None = None, size: tuple[int, int] = CHALLENGE_SIZE,
                    families: str | None = None, arena_seed: int | None = None
                    ) -> SequenceConfig:
    """The :class:`SequenceConfig` of ``kalicalib render --sequence``'s options (None: the
    default); shots are ≥ 30 frames, or an equal share of ``frames`` when that is less."""
    frames, shots, fps = frames or 200, shots or 3, fps or 25
    if frames < 2 * shots:
        raise InputError(f"--frames {frames}: need at least 2 frames per shot (--shots {shots})")
    if size[0] % 2 or size[1] % 2:
        raise InputError(f"--size: a video needs an even width and height, got "
                         f"{size[0]}x{size[1]}")
    return SequenceConfig(n_frames=frames, fps=float(fps), size=size, n_shots=shots,
                          min_shot_frames=min(30, frames // shots),
                          families=families or "holdout", arena_seed=arena_seed)


def run_sequences(args) -> int:
    """``kalicalib render --sequence N``: sequences ``seq_000`` … with seeds seed + k."""
    if args.write_instants or args.flip or args.rezoom or args.repeat != 1:
        raise InputError("--write-instants, --flip, --rezoom and --repeat do not apply to "
                         "--sequence")
    if args.court != "fiba":
        raise InputError(f"--court {args.court}: sequences draw a FIBA court only")
    config = sequence_config(args.frames, args.shots, args.fps, parse_size(args.size),
                             args.appearance, args.arena_seed)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{quoted(out)}: exists and is not a folder")
    for k in range(args.sequence):
        summary = write_sequence(out / f"seq_{k:03d}", args.seed + k, config,
                                 progress=not args.quiet)
        print(f"{summary['frames']} frames, cuts at {summary['cuts']}, written to "
              f"{summary['out']}/")
    return 0


def run(args) -> int:
    """``kalicalib render``."""
    if args.sequence:
        return run_sequences(args)
    if args.frames or args.shots or args.fps or args.arena_seed is not None:
        raise InputError("--frames, --shots, --fps and --arena-seed apply to --sequence only")
    renderer, n = renderer_for(poses_path=args.poses, random_frames=args.random,
                               seed=args.seed, size=parse_size(args.size),
                               distortion=not args.no_distortion, repeat=args.repeat,
                               flip=args.flip, rezoom=args.rezoom,
                               families=args.appearance or "train", court=args.court)
    identity = {"poses": None if args.poses is None else str(Path(args.poses).resolve()),
                "poses_stamp": None if args.poses is None else input_stamp([args.poses]),
                "random": args.random, "seed": args.seed, "size": list(parse_size(args.size)),
                "distortion": not args.no_distortion, "appearance": args.appearance or "train",
                "repeat": args.repeat, "flip": args.flip, "rezoom": args.rezoom,
                "court": args.court}
    previous = signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM, like Ctrl-C, still
    try:  # writes the ground truth of the frames finished
        summary = render_dataset(args.out, renderer, n, instants=args.write_instants,
                                 progress=not args.quiet, identity=identity)
    finally:
        signal.signal(signal.SIGTERM, previous)
    resumed = f", continued from frame {summary['resumed_from']}" if "resumed_from" in summary \
        else ""
    print(printable(f"{summary['frames']} frames written to {quoted(args.out)} "
                    f"({summary['failures']} failed{resumed})"))
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt
