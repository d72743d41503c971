"""``kalicalib dataset info|sample``: inspect a DeepSportRadar folder."""

from __future__ import annotations

import json

from ..datasets.augment import NO_AUGMENT, AugmentConfig
from ..datasets.challenge_views import ChallengeViews
from ..datasets.dsr import DeepSportDataset, format_report, scan
from ..datasets.training import TrainingDataset
from ..errors import InputError
from ..files import write_image
from ..viz import sample_figure


def run_info(args) -> int:
    """``kalicalib dataset info``."""
    report = scan(args.root, decode=args.decode, progress=not args.json)
    print(json.dumps(report.as_dict()) if args.json else format_report(report))
    return 0


def run_sample(args) -> int:
    """``kalicalib dataset sample``."""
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
