"""The ``kalicalib`` command line.

Each command is a ``_cmd_<name>(args)`` function with its parser built in ``build_parser``.
Failures caused by the input print one line (``kalicalib: error: ...``) and exit 2; ``--debug``
shows the traceback instead.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys

from . import __version__
from .errors import KalicalibError, atomic_output


def _cmd_demo(args) -> int:
    from .demo import run_demo

    summary = run_demo(args.out, n_frames=args.frames, weights=args.weights)
    statuses = ", ".join(summary["status"])
    print(f"registered {summary['n']} synthetic frames with {summary['weights']} ({statuses})")
    print(f"official metric against the known cameras: mean {summary['mse_cm']:.1f} cm, "
          f"median {summary['median_cm']:.1f} cm")
    print(f"overlays, predictions and summary written to {summary['out_dir']}/ "
          f"(start with overview.png)")
    return 0


def _cmd_evaluate(args) -> int:
    from .challenge import read_ground_truth_P, read_predictions_P
    from .errors import InputError
    from .metric import is_missing, per_image_errors_cm, summarize

    (width, height), gt = read_ground_truth_P(args.ground_truth)
    pred = read_predictions_P(args.predictions)
    if len(pred) != len(gt):
        raise InputError(f"{args.predictions}: {len(pred)} predictions for {len(gt)} "
                         f"ground-truth views in {args.ground_truth}")
    missing = is_missing(pred)
    errors = per_image_errors_cm(pred, gt, width, height)
    summary = summarize(errors, int(missing.sum()))
    if args.per_image:
        _write_per_image(args.per_image, errors, missing)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        print(f"images          {summary.n}")
        print(f"mean error      {summary.mse_cm:.2f} cm   (the challenge's \"MSE\")")
        print(f"median error    {summary.median_cm:.2f} cm")
        print(f"under 50 cm     {100 * summary.under_50:.1f} %")
        print(f"under 100 cm    {100 * summary.under_100:.1f} %")
        print(f"missing         {summary.missing}")
    return 0


def _write_per_image(path, errors, missing) -> None:
    rows = [{"index": i, "error_cm": float(e), "missing": bool(m)}
            for i, (e, m) in enumerate(zip(errors, missing))]
    with atomic_output(path) as handle:
        if str(path).lower().endswith(".csv"):
            buffer = io.StringIO()
            writer = csv.DictWriter(buffer, fieldnames=["index", "error_cm", "missing"])
            writer.writeheader()
            writer.writerows(rows)
            handle.write(buffer.getvalue())
        else:
            json.dump(rows, handle)


def _cmd_overlay(args) -> int:
    from .challenge import camera_from_entry, load_json
    from .images import read_image, write_image
    from .overlay import draw_court

    image = read_image(args.image)
    entry = load_json(args.camera, "camera JSON")
    if isinstance(entry, list):  # a one-view challenge file is accepted too
        views = [e for e in entry if isinstance(e, dict) and "P" in e]
        entry = views[0] if len(views) == 1 else entry
    camera = camera_from_entry(entry, str(args.camera), (image.shape[1], image.shape[0]))
    write_image(args.out, draw_court(image, camera, thickness=args.thickness))
    print(f"overlay written to {args.out}")
    return 0


def _cmd_dataset_info(args) -> int:
    from .datasets.dsr import format_report, scan

    report = scan(args.root, decode=args.decode, progress=not args.json)
    print(json.dumps(report.as_dict()) if args.json else format_report(report))
    return 0


def _cmd_predict(args) -> int:
    from .predict import predict

    summary = predict(args.inputs, args.out, weights=args.weights, overlay=args.overlay,
                      backend=args.backend, device=args.device, batch_size=args.batch_size,
                      progress=not args.quiet, decoder=args.decoder)
    for line in summary.errors:
        print(f"error: {line}", file=sys.stderr)
    print(summary.text())
    return 0


def _cmd_export(args) -> int:
    from .export import export_onnx
    from .registration import default_weights_path

    report = export_onnx(args.weights or default_weights_path(), args.onnx, opset=args.opset)
    w, h = report.input_size
    print(f"exported {report.path} (input {w}x{h}); max abs diff vs eager: "
          f"{report.max_abs_diff:.3g}")
    return 0


def _cmd_dataset_sample(args) -> int:
    from .datasets.augment import NO_AUGMENT, AugmentConfig
    from .datasets.challenge_views import ChallengeViews
    from .datasets.dsr import DeepSportDataset
    from .datasets.training import TrainingDataset, sample_figure
    from .errors import InputError
    from .images import write_image

    views = ChallengeViews(DeepSportDataset(args.root, split=args.split),
                           distortion=args.distortion, seed=args.seed)
    data = TrainingDataset(views, augment=NO_AUGMENT if args.no_augment else AugmentConfig(),
                           seed=args.seed)
    if not 0 <= args.index < len(data):
        raise InputError(f"--index: {args.index} is outside the {len(data)} views of "
                         f"split {args.split!r}")
    data.set_epoch(args.epoch)
    write_image(args.out, sample_figure(data.sample(args.index)))
    print(f"training sample written to {args.out}")
    return 0


def _parse_size(text: str) -> tuple[int, int]:
    from .errors import InputError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WIDTHxHEIGHT such as 960x540, got {text!r}") from None
    if w < 16 or h < 16:
        raise InputError(f"--size: width and height must be at least 16 px, got {text!r}")
    return w, h


def _cmd_render(args) -> int:
    from .synthetic.job import render_dataset, renderer_for

    renderer, n = renderer_for(poses_path=args.poses, random_frames=args.random,
                               seed=args.seed, size=_parse_size(args.size),
                               distortion=not args.no_distortion, repeat=args.repeat,
                               flip=args.flip, rezoom=args.rezoom)
    summary = render_dataset(args.out, renderer, n, instants=args.write_instants,
                             progress=not args.quiet)
    print(f"{summary['frames']} frames written to {args.out}/ "
          f"({summary['failures']} failed)")
    return 0


def _cmd_train(args) -> int:
    import os

    from .train import run_from_args

    result = run_from_args(args.config, args.out, args.data, args.synthetic, args.resume,
                           args.epochs, args.pretrained, args.device, not args.quiet,
                           args.init)
    best = result.best_val_mse_cm
    if int(os.environ.get("RANK", "0")) != 0:  # torchrun: rank 0 reports
        return 0
    print(f"trained {result.epochs_done} epochs into {args.out}/ (best val "
          f"{best:.2f} cm)" if best < float("inf") else
          f"trained {result.epochs_done} epochs into {args.out}/")
    return 0


def _cmd_ablate(args) -> int:
    from pathlib import Path

    from .ablate import default_configs, load_rows, run_ablation
    from .train import make_sources

    overrides = {"optim": {"epochs": args.epochs}} if args.epochs else None
    paths = [Path(p) for p in args.configs] if args.configs else default_configs()
    rows = load_rows(paths, Path(args.base) if args.base else None, overrides)
    split = "real val split (folds B)" if args.data else "synthetic val frames"
    table = run_ablation(rows, args.out, lambda cfg: make_sources(cfg, args.data, args.synthetic),
                         split, progress=not args.quiet, resume=args.resume)
    failed = [r.name for r in rows if r.error]
    print(table.read_text(), end="")
    print(f"table written to {table}" + (f" ({len(failed)} runs failed: {failed})" if failed else ""))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kalicalib",
        description="Basketball court registration: court↔image homography and camera.")
    parser.add_argument("--version", action="version", version=f"kalicalib {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("demo", help="run the main job on bundled defaults")
    p.add_argument("--out", default="kalicalib-demo", help="output folder (default ./kalicalib-demo)")
    p.add_argument("--frames", type=int, default=4, help="frames to render and register")
    p.add_argument("--weights", help="checkpoint or .onnx (default: the bundled model)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("evaluate", help="score predictions with the official metric")
    p.add_argument("predictions", help="EvalAI predictions.json")
    p.add_argument("ground_truth", help="challenge ground-truth JSON")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--per-image", metavar="FILE", help="write per-image errors (.csv or .json)")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("overlay", help="draw a camera's court lines over an image")
    p.add_argument("image", help="input image")
    p.add_argument("--camera", required=True, help="JSON with one challenge element (at least P)")
    p.add_argument("--out", required=True, help="output image (.png, .jpg)")
    p.add_argument("--thickness", type=int, default=2, help="line thickness in px")
    p.set_defaults(func=_cmd_overlay)

    p = sub.add_parser("dataset", help="inspect a DeepSportRadar dataset folder")
    dataset_sub = p.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    q = dataset_sub.add_parser("info", help="arenas, instants, views, image sizes, problems")
    q.add_argument("root", help="folder holding basketball-instants-dataset.json")
    q.add_argument("--decode", action="store_true", help="decode every image, not just headers")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    q.set_defaults(func=_cmd_dataset_info)
    q = dataset_sub.add_parser("sample", help="write a training item with its targets (PNG)")
    q.add_argument("root", help="folder holding basketball-instants-dataset.json")
    q.add_argument("--out", required=True, help="output image (.png)")
    q.add_argument("--split", default="train", help="train, val, test, trainval or all")
    q.add_argument("--index", type=int, default=0, help="view index in the split")
    q.add_argument("--epoch", type=int, default=0, help="epoch (train views change with it)")
    q.add_argument("--seed", type=int, default=0, help="base seed")
    q.add_argument("--distortion", default="challenge", choices=["challenge", "undistort"],
                   help="the challenge's quirk (default) or proper undistortion")
    q.add_argument("--no-augment", action="store_true", help="no flip, no colour jitter")
    q.set_defaults(func=_cmd_dataset_sample)

    p = sub.add_parser("predict", help="register images: cameras, overlays, predictions.json")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="images, folders or globs")
    p.add_argument("--weights", help="checkpoint .pt or exported .onnx (default: bundled model)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overlay", action="store_true", help="also write <stem>.png overlays")
    p.add_argument("--backend", choices=("torch", "onnx"),
                   help="network runtime (default: by the weights' suffix)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="default cpu")
    p.add_argument("--batch-size", type=int, default=1, help="images per network call")
    p.add_argument("--decoder", choices=("argmax", "channel"), default="argmax",
                   help="keypoint decoder: argmax region (official code, default) or whole "
                        "channel (paper)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_predict)

    p = sub.add_parser("export", help="export the network to ONNX and verify it against eager")
    p.add_argument("--weights", help="checkpoint .pt (default: bundled model)")
    p.add_argument("--onnx", required=True, metavar="OUT.onnx", help="output file")
    p.add_argument("--opset", type=int, default=18, help="ONNX opset (default 18)")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("render", help="render synthetic broadcast frames with exact cameras")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--poses", metavar="FILE", help="challenge ground-truth JSON of real poses")
    src.add_argument("--random", type=int, metavar="N", help="N frames of sampled poses")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--size", default="960x540", help="frame size WxH (default 960x540)")
    p.add_argument("--write-instants", action="store_true",
                   help="also write the Kaggle basketball-instants layout under OUT/instants/")
    p.add_argument("--no-distortion", action="store_true", help="no radial lens distortion")
    p.add_argument("--repeat", type=int, default=1, metavar="K",
                   help="with --poses: render each pose K times (default 1)")
    p.add_argument("--flip", action="store_true", help="with --poses: mirror half the views")
    p.add_argument("--rezoom", metavar="LO,HI",
                   help="with --poses: re-crop at LO–HI × the px/m of each view, e.g. 0.8,1.25")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("train", help="train the network (resume, DDP via torchrun, AMP)")
    p.add_argument("--config", required=True, help="training config YAML (e.g. configs/paper.yaml)")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="ROOT", help="the Kaggle basketball-instants-dataset folder")
    src.add_argument("--synthetic", action="store_true", help="synthetic frames (config data.synthetic)")
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR/last.pt exactly")
    p.add_argument("--epochs", type=int, help="override optim.epochs")
    p.add_argument("--pretrained", metavar="PATH|imagenet|none", help="override net.pretrained")
    p.add_argument("--init", metavar="WEIGHTS|bundled|none",
                   help="start every weight from a kalicalib checkpoint (fine-tuning; "
                        "'bundled' = the shipped model); overrides the config's init")
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: cuda when available)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("ablate", help="rerun the paper's ablation table (Markdown)")
    p.add_argument("--out", required=True, help="folder for the runs and ablation.md")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="ROOT", help="the Kaggle basketball-instants-dataset folder")
    src.add_argument("--synthetic", action="store_true", help="synthetic frames")
    p.add_argument("--configs", nargs="+", metavar="CFG",
                   help="row configs (default configs/paper.yaml + configs/ablation/*.yaml)")
    p.add_argument("--base", metavar="CFG", help="replace each row's base: config (e.g. a small CPU one)")
    p.add_argument("--epochs", type=int, help="override optim.epochs for every row")
    p.add_argument("--resume", action="store_true", help="continue unfinished runs")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_ablate)

    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KalicalibError as exc:
        if args.debug:
            raise
        print(f"kalicalib: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kalicalib: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
