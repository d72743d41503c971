"""Output folders for the ``kalicalib review`` tests, made without the network: a rendered
sequence and a ``cameras.jsonl`` of its true cameras, one frame's replaced by a wrong one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kalicalib.challenge import camera_to_entry, read_ground_truth
from kalicalib.court import FIBA
from kalicalib.review.landmarks import court_landmarks
from kalicalib.synthetic.sequence import SequenceConfig, write_sequence

TINY = SequenceConfig(n_frames=16, size=(320, 180), n_shots=2, min_shot_frames=8, players=2)
WRONG_FRAME = 5  # its camera is replaced by another frame's, and it is the least confident


def video_folder(root: Path, seed: int = 11, config: SequenceConfig = TINY) -> dict:
    """``root/seq`` (sequence.mp4, ground truth) and ``root/out`` (what `video` writes).
    Returns paths, the true cameras and the shots."""
    seq = root / "seq"
    write_sequence(seq, seed, config, progress=False)
    record = json.loads((seq / "sequence.json").read_text())
    _, truth = read_ground_truth(seq / "ground_truth.json")
    out = root / "out"
    out.mkdir()
    lines = []
    for f in record["frames"]:
        i = f["frame"]
        camera = truth[(i + 3) % len(truth)] if i == WRONG_FRAME else truth[i]
        lines.append({"frame": i, "time_s": f["time_s"], "shot": f["shot"],
                      "cut": i in record["cuts"], "source": "keyframe" if i == 0 else "tracked",
                      "confidence": 0.05 if i == WRONG_FRAME else 0.9 - 0.01 * i,
                      "keyframes": [0], "camera": camera_to_entry(camera)})
    (out / "cameras.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    points = root / "points.json"
    points.write_text(json.dumps([{"frame": i, "points": [[160.0, 150.0], [100.0, 160.0]],
                                   "ids": [1, 2]} for i in range(config.n_frames)]))
    (out / "run.json").write_text(json.dumps({"input": str((seq / "sequence.mp4").resolve()),
                                              "court": "fiba", "points": str(points)}))
    (out / "summary.json").write_text(json.dumps({"frames": config.n_frames}))
    return {"seq": seq, "out": out, "truth": truth, "size": config.size,
            "shots": np.array([f["shot"] for f in record["frames"]]), "cuts": record["cuts"]}


def true_landmarks(camera, size, n: int = 4, margin_px: float = 6.0, court=FIBA):
    """``n`` landmarks in view of ``camera``, spread out (farthest first): (names, court cm
    (n, 2), image px (n, 2))."""
    marks = court_landmarks(court)
    xy = np.array([[x, y] for _, x, y in marks])
    px, front = camera.court_to_image(xy)
    w, h = size
    inside = np.flatnonzero(front & (px[:, 0] > margin_px) & (px[:, 0] < w - 1 - margin_px)
                            & (px[:, 1] > margin_px) & (px[:, 1] < h - 1 - margin_px))
    if len(inside) < n:
        raise AssertionError(f"only {len(inside)} landmarks in view")
    centre = px[inside].mean(axis=0)
    chosen = [int(inside[np.argmax(np.linalg.norm(px[inside] - centre, axis=1))])]
    while len(chosen) < n:  # the farthest from those chosen, never on a line with two
        score = []
        for i in inside:
            flat = any(abs(_cross(xy[b] - xy[a], xy[i] - xy[a])) < 0.05 * max(
                np.sum((xy[b] - xy[a]) ** 2), np.sum((xy[i] - xy[a]) ** 2))
                for k, a in enumerate(chosen) for b in chosen[k + 1:])
            gap = min(np.linalg.norm(px[i] - px[j]) for j in chosen)
            score.append(-1.0 if flat or i in chosen else gap)
        if max(score) <= 0:
            raise AssertionError("no landmarks in general position in view")
        chosen.append(int(inside[int(np.argmax(score))]))
    return [marks[i][0] for i in chosen], xy[chosen], px[chosen]


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])
