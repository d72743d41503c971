"""``kalicalib evaluate``: the official challenge metric of a predictions file."""

from __future__ import annotations

import csv
import io
import json
import sys

from ..challenge import read_ground_truth_P, read_predictions_P
from ..errors import InputError
from ..files import write_text
from ..metric import is_missing, per_image_errors_cm, summarize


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


def run(args) -> int:
    """``kalicalib evaluate``."""
    (width, height), gt = read_ground_truth_P(args.ground_truth)
    pred = read_predictions_P(args.predictions)
    if len(pred) != len(gt):
        raise InputError(f"{args.predictions}: {len(pred)} predictions for {len(gt)} "
                         f"ground-truth views in {args.ground_truth}")
    missing = is_missing(pred)
    if missing.any():
        print(f"warning: {int(missing.sum())} of {len(pred)} predictions have no P and are "
              "scored as missing", file=sys.stderr)
    errors = per_image_errors_cm(pred, gt, width, height)
    summary = summarize(errors, int(missing.sum()))
    if args.per_image:
        write_per_image(args.per_image, errors, missing)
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
