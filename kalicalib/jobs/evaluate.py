"""``kalicalib evaluate``: the official challenge metric of a predictions file, and with
``--against`` its paired comparison with another one (:func:`kalicalib.metric.compare_paired`)."""

from __future__ import annotations

import csv
import io
import json
import sys

from ..challenge import read_ground_truth_P, read_predictions_P
from ..errors import InputError, printable
from ..files import quoted, write_text
from ..metric import compare_paired, is_missing, per_image_errors_cm, summarize


def write_per_image(path, errors, missing) -> None:
    """Per-image errors as CSV (``.csv``) or JSON (any other suffix), atomically."""
    rows = [{"index": i, "error_cm": float(e), "missing": bool(m)}
            for i, (e, m) in enumerate(zip(errors, missing))]
    if str(path).lower().endswith(".csv"):
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=["index", "error_cm", "missing"])
        writer.writeheader()
        writer.writerows(rows)
        write_text(path, buffer.getvalue())
    else:
        write_text(path, json.dumps(rows))


def _errors(path, gt, size) -> tuple:
    """(per-image errors, missing mask) of the predictions file ``path``."""
    pred = read_predictions_P(path)
    if len(pred) != len(gt):
        raise InputError(f"{quoted(path)}: {len(pred)} predictions for {len(gt)} ground-truth "
                         "views")
    missing = is_missing(pred)
    if missing.any():
        print(printable(f"warning: {quoted(path)}: {int(missing.sum())} of {len(pred)} "
                        "predictions have no P or an unusable one (not finite, or a singular "
                        "floor homography) and are scored as missing"), file=sys.stderr)
    return per_image_errors_cm(pred, gt, *size), missing


def run(args) -> int:
    """``kalicalib evaluate``; with ``--against`` also the paired comparison with another
    predictions file of the same frames."""
    size, gt = read_ground_truth_P(args.ground_truth)
    errors, missing = _errors(args.predictions, gt, size)
    other = _errors(args.against, gt, size) if args.against else None
    summary = summarize(errors, int(missing.sum()))
    if args.per_image:
        write_per_image(args.per_image, errors, missing)
    out = summary.as_dict()
    if other is not None:
        versus = summarize(other[0], int(other[1].sum()))
        paired = compare_paired(errors, other[0])
        out["against"] = {"predictions": str(args.against), **versus.as_dict(),
                          **paired.as_dict()}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"images          {summary.n}")
    print(f"mean error      {summary.mse_cm:.2f} cm   (the challenge's \"MSE\")")
    print(f"median error    {summary.median_cm:.2f} cm")
    print(f"under 50 cm     {100 * summary.under_50:.1f} %")
    print(f"under 100 cm    {100 * summary.under_100:.1f} %")
    print(f"missing         {summary.missing}")
    if other is not None:
        a = out["against"]
        ci = "no interval: an error is infinite" if paired.ci95_cm is None else \
            "95 % bootstrap interval {:+.2f} … {:+.2f}".format(*paired.ci95_cm)
        print(f"against         {args.against}: mean {a['mse_cm']:.2f} cm, median "
              f"{a['median_cm']:.2f} cm")
        print(f"mean difference {paired.mean_difference_cm:+.2f} cm ({ci}; this minus that)")
        print(f"frames          {paired.better} better, {paired.worse} worse (by more than "
              f"0.5 cm) of {paired.n}")
    return 0
