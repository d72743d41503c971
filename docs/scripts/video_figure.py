"""docs/video_overlay.png and docs/video_error_trace.png: ``kalicalib video`` on a rendered
hold-out sequence (seed 2000, a tuning seed), with the players' true feet as the "detector".

Usage: python docs/scripts/video_figure.py [--work /tmp/kalicalib-video-eval]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kalicalib.challenge import read_ground_truth, read_predictions_P  # noqa: E402
from kalicalib.files import write_image  # noqa: E402
from kalicalib.jobs.video import video  # noqa: E402
from kalicalib.metric import per_image_errors_cm  # noqa: E402
from kalicalib.registration import Registrar  # noqa: E402
from kalicalib.synthetic.scene import build_arena  # noqa: E402
from kalicalib.synthetic.seeding import stream_rng  # noqa: E402
from kalicalib.synthetic.sequence import (SequenceConfig, _cast, plan_sequence,  # noqa: E402
                                          write_sequence)
from kalicalib.video.io import FrameSource  # noqa: E402

DOCS = Path(__file__).resolve().parents[1]
SEED = 2000


def feet_points(seed: int, config: SequenceConfig, cameras) -> list[dict]:
    """Per frame the image pixels of the players' feet (as render_sequence places them)."""
    plan = plan_sequence(seed, config)
    arena = build_arena(stream_rng(seed, "sequence-arena"), config.appearance)
    runners = _cast(stream_rng(seed, "sequence-players"), arena.team_bgr, config.players)
    out = []
    for i, camera in enumerate(cameras):
        feet = np.array([r.at(plan.play_cm[i], i / config.fps, arena.court).foot_cm
                         for r in runners])
        px, ok = camera.world_to_image(np.column_stack([feet, np.zeros(len(feet))]))
        w, h = config.size
        inside = ok & (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        out.append({"frame": i, "points": px[inside].round(1).tolist(),
                    "ids": [int(k) for k in np.flatnonzero(inside)]})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--work", default="/tmp/kalicalib-video-eval")
    parser.add_argument("--frame", type=int, default=60, help="the frame shown")
    args = parser.parse_args()
    config = SequenceConfig(n_frames=200, n_shots=3)
    folder = Path(args.work) / f"seq_{SEED}_200x3"
    if not (folder / "sequence.json").exists():
        write_sequence(folder, SEED, config)
    _, cameras = read_ground_truth(folder / "ground_truth.json")
    points = folder / "feet.json"
    points.write_text(json.dumps(feet_points(SEED, config, cameras)))
    out = folder / "video_out"
    video(folder / "sequence.mp4", out, overlay=True, minimap=True, points_path=points)
    still = next(f for f in FrameSource(out / "overlay.mp4").frames(args.frame))
    write_image(DOCS / "video_overlay.png", still.image)

    gt = np.stack([c.P for c in cameras])
    e_video = per_image_errors_cm(read_predictions_P(out / "predictions.json"), gt)
    cache = folder / "per_frame_P.npy"
    if cache.exists():
        P_single = np.load(cache)
    else:
        registrar = Registrar.from_checkpoint()
        P_single = np.stack([registrar.register(f.image).camera.P
                             for f in FrameSource(folder / "sequence.mp4").frames()])
    e_single = per_image_errors_cm(P_single, gt)
    records = [json.loads(line) for line in (out / "cameras.jsonl").read_text().splitlines()]
    fig, ax = plt.subplots(figsize=(9, 3.2), dpi=110)
    t = np.arange(len(gt))
    ax.plot(t, e_single, color="tab:red", lw=1, label="kalicalib predict, frame by frame")
    ax.plot(t, e_video, color="tab:blue", lw=1.5, label="kalicalib video (offline)")
    for r in records:
        if r["cut"]:
            ax.axvline(r["frame"], color="k", ls="--", lw=0.8)
    keys = [r["frame"] for r in records if r["source"] == "keyframe"]
    ax.plot(keys, e_video[keys], "o", ms=3, color="tab:blue", label="keyframes (network)")
    ax.set_yscale("log")
    ax.set_xlabel("frame (dashed: cuts found)")
    ax.set_ylabel("official metric, cm")
    ax.set_title(f"hold-out sequence {SEED}: mean {e_single.mean():.1f} cm frame by frame, "
                 f"{e_video.mean():.1f} cm video", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(DOCS / "video_error_trace.png")
    print(f"wrote {DOCS / 'video_overlay.png'} and {DOCS / 'video_error_trace.png'}")


if __name__ == "__main__":
    main()
