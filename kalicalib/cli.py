"""The ``kalicalib`` command line: the parser and the dispatch to :mod:`kalicalib.jobs`.

Each command names its job as ``"module:function"``; the job module is imported only when
its command runs, so ``kalicalib --help`` and the torch-free commands never import torch.
Failures caused by the input print one line (``kalicalib: error: ...``) and exit 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .court import COURTS
from .errors import KalicalibError, printable


_EXTRAS = {"fastapi": "review", "uvicorn": "review", "starlette": "review"}  # module → extra


def _job(name: str) -> str:
    return f"kalicalib.jobs.{name}"


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors on one line, like every other kalicalib error (exit 2)."""

    def error(self, message):
        self.exit(2, f"kalicalib: error: {message} (see {self.prog} --help)\n")


def _whole(minimum: int):
    """argparse type: a whole number ≥ ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be ≥ {minimum}, got {value}")
        return value
    return parse


_count, _natural = _whole(1), _whole(0)


def _weights_options(p) -> None:
    """``--weights`` (one or more: the first registers, the others are pooled experts),
    ``--fast`` and ``--no-search``."""
    p.add_argument("--weights", nargs="+", metavar="W",
                   help="checkpoint .pt or exported .onnx (default: bundled model); more than "
                        "one: every network's heatmaps judge every hypothesis, their "
                        "likelihoods add (the first one's keypoints are voted on)")
    p.add_argument("--fast", action="store_true",
                   help="the first network of --weights alone (no experts pooled)")
    p.add_argument("--no-search", action="store_true",
                   help="voting's choice alone: no global search of the heatmaps' likelihood "
                        "and no likelihood chooser")


def _court_option(p, help_text: str) -> None:
    """``--court``: one of the known courts; an unknown name is a one-line error listing them."""
    p.add_argument("--court", default="fiba", choices=sorted(COURTS),
                   help=f"{help_text} (default fiba)")


def _backend_options(p) -> None:
    p.add_argument("--backend", choices=("auto", "torch", "onnx"),
                   help="network runtime; auto (the default for a .pt on CPU): onnxruntime on "
                        "an export made once into ~/.cache/kalicalib ($KALICALIB_CACHE), torch "
                        "when that cannot be done; onnx: an .onnx file (its default)")
    p.add_argument("--precision", choices=("int8", "fp32"),
                   help="network precision with onnxruntime: int8 (the default of auto where "
                        "it runs at least 1.2x as fast as fp32 on this CPU, timed once; a static "
                        "int8 model, used when its check against fp32 passed, else fp32 saying "
                        "why) or fp32 (the default of onnx and torch); $KALICALIB_PRECISION sets "
                        "the default")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="kalicalib",
        description="Basketball court registration: court↔image homography and camera.")
    parser.add_argument("--version", action="version", version=f"kalicalib {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("demo", help="run the main job on bundled defaults")
    p.add_argument("--out", default="kalicalib-demo", help="output folder (default ./kalicalib-demo)")
    p.add_argument("--frames", type=_count, default=4, help="frames to render and register")
    p.add_argument("--weights", help="checkpoint or .onnx (default: the bundled model)")
    p.add_argument("--courts", default="fiba,nba,ncaa", metavar="LIST",
                   help="courts the frames cycle through (default fiba,nba,ncaa: one of each)")
    p.set_defaults(job=_job("demo:run"))

    p = sub.add_parser("evaluate", help="score predictions with the official metric")
    p.add_argument("predictions", help="EvalAI predictions.json")
    p.add_argument("ground_truth", help="challenge ground-truth JSON")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--per-image", metavar="FILE", help="write per-image errors (.csv or .json)")
    p.add_argument("--against", metavar="OTHER.json",
                   help="another predictions file of the same frames: the paired mean "
                        "difference with its 95 %% bootstrap interval, frames won and lost")
    p.set_defaults(job=_job("evaluate:run"))

    p = sub.add_parser("overlay", help="draw a camera's court lines over an image")
    p.add_argument("image", help="input image")
    p.add_argument("--camera", required=True, help="JSON with one challenge element (at least P)")
    p.add_argument("--out", required=True, help="output image (.png, .jpg)")
    p.add_argument("--thickness", type=_count, default=2, help="line thickness in px")
    _court_option(p, "the court drawn")
    p.set_defaults(job=_job("overlay:run"))

    p = sub.add_parser("dataset", help="inspect a DeepSportRadar dataset folder")
    dataset_sub = p.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    q = dataset_sub.add_parser("info", help="arenas, instants, views, image sizes, problems")
    q.add_argument("root", help="folder holding basketball-instants-dataset.json")
    q.add_argument("--decode", action="store_true", help="decode every image, not just headers")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    q.set_defaults(job=_job("dataset:run_info"))
    q = dataset_sub.add_parser("sample", help="write a training item with its targets (PNG)")
    q.add_argument("root", help="folder holding basketball-instants-dataset.json")
    q.add_argument("--out", required=True, help="output image (.png)")
    q.add_argument("--split", default="train", help="train, val, test, trainval or all")
    q.add_argument("--index", type=_natural, default=0, help="view index in the split")
    q.add_argument("--epoch", type=_natural, default=0, help="epoch (train views change with it)")
    q.add_argument("--seed", type=_natural, default=0, help="base seed")
    q.add_argument("--distortion", default="challenge", choices=["challenge", "undistort"],
                   help="the challenge's quirk (default) or proper undistortion")
    q.add_argument("--no-augment", action="store_true", help="no flip, no colour jitter")
    q.set_defaults(job=_job("dataset:run_sample"))

    p = sub.add_parser("predict", help="register images: cameras, overlays, predictions.json")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="images, folders or globs")
    _weights_options(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overlay", action="store_true", help="also write <stem>.png overlays")
    _backend_options(p)
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="default cpu")
    p.add_argument("--batch-size", type=_count, default=4,
                   help="images per network call (default 4)")
    p.add_argument("--no-pipeline", action="store_true",
                   help="one stage at a time: decode a batch, run the network, post-process, "
                        "then the next (by default the three overlap; same outputs)")
    p.add_argument("--decoder", choices=("argmax", "channel"), default="argmax",
                   help="keypoint decoder: argmax region (official code, default) or whole "
                        "channel (paper)")
    p.add_argument("--no-voting", action="store_true",
                   help="one RANSAC pass instead of hypotheses judged by the painted lines")
    p.add_argument("--no-refine", action="store_true",
                   help="no refinement of the fit against the painted lines")
    p.add_argument("--no-second-opinion", action="store_true",
                   help="never register the mirrored image of a frame that falls back or is "
                        "unsure (confidence < 0.2); by default the more confident is kept")
    p.add_argument("--no-rescue", action="store_true",
                   help="weights made by `kalicalib adapt` name their starting weights, which "
                        "by default also register the images the adapted ones fall back on or "
                        "are unsure of (confidence < 0.6), and the one the painted lines support "
                        "better is kept; never")
    p.add_argument("--tta", action="store_true",
                   help="test-time augmentation: read every image and its mirror, register "
                        "the mean heatmaps (twice the network time; more accurate)")
    p.add_argument("--principal-point", default="auto", metavar="MODE",
                   help="centre (full frames: the image centre), free (crops: placed by the "
                        "backboards and rims in view, else nearest the centre), U,V in px, or "
                        "auto (default): free for 960x540 images — the challenge's crops — "
                        "centre for every other size")
    _court_option(p, "the court in the images: cameras, homographies and overlays are in its "
                     "frame")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(job=_job("predict:run"))

    p = sub.add_parser("export", help="export the network to ONNX and verify it against eager")
    p.add_argument("--weights", help="checkpoint .pt (default: bundled model)")
    p.add_argument("--onnx", required=True, metavar="OUT.onnx", help="output file")
    p.add_argument("--opset", type=_count, default=18, help="ONNX opset (default 18)")
    p.set_defaults(job=_job("export:run"))

    p = sub.add_parser("render", help="render synthetic broadcast frames with exact cameras")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--poses", metavar="FILE", help="challenge ground-truth JSON of real poses")
    src.add_argument("--random", type=_count, metavar="N", help="N frames of sampled poses")
    src.add_argument("--sequence", type=_count, metavar="N",
                     help="N broadcast video sequences (OUT/seq_000/ …, seeds SEED+k): "
                          "sequence.mp4 + ground_truth.json + sequence.json")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=_natural, default=0, help="random seed (default 0)")
    p.add_argument("--size", default="960x540", help="frame size WxH (default 960x540)")
    p.add_argument("--write-instants", action="store_true",
                   help="also write the Kaggle basketball-instants layout under OUT/instants/")
    p.add_argument("--no-distortion", action="store_true", help="no radial lens distortion")
    p.add_argument("--appearance", choices=("train", "holdout", "harsh"),
                   help="appearance families: what training draws (the default for frames), "
                        "the held-out families training never draws (the default for "
                        "--sequence), or those beyond the training ranges")
    p.add_argument("--frames", type=_count, metavar="F",
                   help="with --sequence: frames per sequence (default 200)")
    p.add_argument("--shots", type=_count, metavar="S",
                   help="with --sequence: camera shots per sequence, S-1 cuts (default 3)")
    p.add_argument("--fps", type=_count, metavar="R",
                   help="with --sequence: frames per second of the video (default 25)")
    p.add_argument("--arena-seed", type=int, metavar="A",
                   help="with --sequence: draw the arena (floor, stands, boards, kits) from "
                        "seed A, so that sequences of other seeds are games in one venue "
                        "(default: each sequence its own arena)")
    p.add_argument("--repeat", type=_count, default=1, metavar="K",
                   help="with --poses: render each pose K times (default 1)")
    p.add_argument("--flip", action="store_true", help="with --poses: mirror half the views")
    p.add_argument("--rezoom", metavar="LO,HI",
                   help="with --poses: re-crop at LO–HI × the px/m of each view, e.g. 0.8,1.25")
    _court_option(p, "the court drawn; cameras of --poses face its centre")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(job=_job("render:run"))

    p = sub.add_parser("video", help="register every frame of a video (cuts, tracking, one "
                       "camera per shot)")
    p.add_argument("input", help="video file (mp4, mov, mkv, avi …) or a folder of frames")
    p.add_argument("--out", required=True, help="output folder (a rerun continues it)")
    _weights_options(p)
    _backend_options(p)
    _court_option(p, "the venue's court: followed, drawn in overlays and minimaps")
    p.add_argument("--start", type=float, metavar="T", help="first second to process")
    p.add_argument("--end", type=float, metavar="T", help="stop at this second")
    p.add_argument("--mode", default="offline", choices=["offline", "online"],
                   help="offline: each shot smoothed as a whole (default); online: causal, "
                        "each frame out 8 frames after it came in")
    p.add_argument("--keyframe-every", type=_count, default=25, metavar="N",
                   help="register with the network at least every N frames (default 25)")
    p.add_argument("--keyframe-voting", default="unfollowed",
                   choices=("unfollowed", "always", "never"),
                   help="hypothesis voting on keyframes: unfollowed (default) only where no view "
                        "is followed (a shot's start), always (slower, more accurate), never")
    p.add_argument("--overlay", action="store_true", help="write OUT/overlay.mp4")
    p.add_argument("--minimap", action="store_true",
                   help="minimap inset in the overlay (alone: OUT/minimap.mp4)")
    p.add_argument("--points", metavar="DETECTIONS.json",
                   help='per-frame image points for the minimap, [{"frame": i, "points": '
                        '[[u, v], …], "ids": […]}] (e.g. players\' feet); masked from tracking')
    p.add_argument("--corrections", metavar="FILE",
                   help="corrections.json of `kalicalib review`: those frames keep their "
                        "corrected cameras and anchor their shots")
    p.add_argument("--fps", type=float, default=25.0,
                   help="frame rate of a folder of frames (default 25)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(job=_job("video:run"))

    p = sub.add_parser("review", help="look at a registered video or images in the browser "
                       "and correct the frames that are wrong")
    p.add_argument("dir", metavar="DIR", help="an output folder of `kalicalib video` or `predict`")
    p.add_argument("--port", type=_whole(1), default=8765, help="default 8765")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.set_defaults(job=_job("review:run"))
    p = sub.add_parser("batch", help="register many videos and folders, on this machine or a "
                       "Ray cluster (docs/BATCH.md)")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="videos, folders of images, globs, or manifests (.csv, .jsonl: path, "
                        "name, kind, court, weights, start, end, points)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: DIR/<item>/, DIR/summary.csv (a rerun skips finished "
                        "items)")
    p.add_argument("--engine", default="local", choices=("local", "ray"),
                   help="local: worker processes on this machine (default); ray: Ray actors "
                        "(pip install 'kalicalib[ray]')")
    p.add_argument("--workers", type=_count, metavar="N",
                   help="workers, each loading the network once (default: local one per two "
                        "cores; ray one per CPU, or per GPU with --device cuda)")
    p.add_argument("--address", metavar="ADDR",
                   help="with --engine ray: join a running cluster (auto, HOST:PORT, "
                        "ray://HOST:PORT); default: start a local one")
    p.add_argument("--retries", type=_natural, default=2, metavar="N",
                   help="tries more for an item whose worker died (default 2); each continues "
                        "from what the item wrote")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="default cpu")
    p.add_argument("--weights", help="checkpoint or .onnx (default: the bundled model)")
    _court_option(p, "the court of every item a manifest gives none")
    p.add_argument("--folders", default="stills", choices=("stills", "video"),
                   help="a folder is stills (`kalicalib predict`, default) or the frames of "
                        "one video (`kalicalib video`)")
    p.add_argument("--mode", default="offline", choices=["offline", "online"],
                   help="videos: as `kalicalib video --mode` (default offline)")
    p.add_argument("--keyframe-every", type=_count, default=25, metavar="N",
                   help="videos: as `kalicalib video --keyframe-every` (default 25)")
    p.add_argument("--fps", type=float, default=25.0,
                   help="frame rate of folders of frames (default 25)")
    p.add_argument("--overlay", action="store_true",
                   help="videos: overlay.mp4; stills: <stem>.png overlays")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(job=_job("batch:run"))

    p = sub.add_parser("adapt", help="self-train the model on your own unlabelled footage")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="videos and folders of consecutive frames (labelled by the video "
                        "registrar, sampled by shot and view), images, folders or globs "
                        "(each image labelled alone)")
    p.add_argument("--out", required=True, help="output folder (a rerun continues it)")
    p.add_argument("--weights", help="checkpoint .pt to adapt (default: the bundled model)")
    _court_option(p, "the venue's court")
    p.add_argument("--labels", metavar="GT.json",
                   help="a few exactly labelled frames (challenge ground truth, images beside "
                        "it as `kalicalib render` writes them, or the corrections.json of "
                        "`kalicalib review`): trained on and measured")
    p.add_argument("--rounds", type=_count, default=2, help="label → fine-tune rounds (default 2)")
    p.add_argument("--budget-minutes", type=float, default=15.0, metavar="M",
                   help="time for the whole adaptation (default 15)")
    p.add_argument("--max-frames", type=_count, default=500, metavar="N",
                   help="frames sampled from the inputs (default 500)")
    p.add_argument("--zoom-share", type=float, default=0.0, metavar="S",
                   help="share of the confirmed frames trained on as a tighter view, zoomed "
                        "1–2.5× (default 0: off; 0.5 did not help on the tuning sets)")
    p.add_argument("--blend", type=float, metavar="S",
                   help="share of the fine-tuned weights in OUT/model.pt, the rest the starting "
                        "weights' (a weight-space ensemble: keeps more of what the starting "
                        "model knew); 1 = fine-tuned alone (default 0.75, "
                        "chosen on the project's tuning sets; docs/ADAPT.md)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="default cpu")
    p.add_argument("--precision", choices=("int8", "fp32"),
                   help="of the network that labels the frames on CPU (onnxruntime): int8 "
                        "(default where it is faster than fp32 on this CPU and its check against "
                        "fp32 passed) or fp32")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(job=_job("adapt:run"))

    p = sub.add_parser("train", help="train the network (resume, DDP via torchrun, AMP)")
    p.add_argument("--config", required=True, help="training config: a YAML file or a bundled config's name "
                        "(paper, release_cpu, release_cpu_ft, cpu_small, ...)")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="ROOT", help="the Kaggle basketball-instants-dataset folder")
    src.add_argument("--synthetic", action="store_true", help="synthetic frames (config data.synthetic)")
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR/last.pt exactly")
    p.add_argument("--epochs", type=_count, help="override optim.epochs")
    p.add_argument("--pretrained", metavar="PATH|imagenet|none", help="override net.pretrained")
    p.add_argument("--init", metavar="WEIGHTS|bundled|none",
                   help="start every weight from a kalicalib checkpoint (fine-tuning; "
                        "'bundled' = the shipped model); overrides the config's init")
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: cuda when available)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(job=_job("train:run"))

    p = sub.add_parser("ablate", help="rerun the paper's ablation table (Markdown)")
    p.add_argument("--out", required=True, help="folder for the runs and ablation.md")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="ROOT", help="the Kaggle basketball-instants-dataset folder")
    src.add_argument("--synthetic", action="store_true", help="synthetic frames")
    p.add_argument("--configs", nargs="+", metavar="CFG",
                   help="row configs (default: the bundled paper + ablation/* configs)")
    p.add_argument("--base", metavar="CFG", help="replace each row's base: config (e.g. a small CPU one)")
    p.add_argument("--epochs", type=_count, help="override optim.epochs for every row")
    p.add_argument("--resume", action="store_true", help="continue unfinished runs")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(job=_job("ablate:run"))

    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (already printed)
        return int(exc.code or 0)
    module, function = args.job.split(":")
    try:
        job = getattr(importlib.import_module(module), function)
    except ModuleNotFoundError as exc:  # an optional dependency of this command
        if args.debug or (exc.name or "kalicalib").startswith("kalicalib"):
            raise
        extra = _EXTRAS.get(exc.name.split(".")[0], "onnx")
        print(f"kalicalib: error: {args.command} needs {exc.name}, which is not installed "
              f"(pip install 'kalicalib[{extra}]' torch==2.13.0)", file=sys.stderr)
        return 2
    try:
        return job(args)
    except KalicalibError as exc:
        if args.debug:
            raise
        print(f"kalicalib: error: {printable(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kalicalib: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
