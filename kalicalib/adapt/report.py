"""What ``kalicalib adapt``'s report says of a round's labelling (``report.json``)."""

from __future__ import annotations

import numpy as np

from .pseudo import reason_kinds


def label_sources(frames: list[dict], labelling: list[dict]) -> list[dict]:
    """Per input and label source ("video" or "single frame"): frames, registered (an
    ``ok`` registration; a camera from the video registrar), kept, and why not (counts)."""
    rows: dict = {}
    for f, v in zip(frames, labelling):
        label = f.get("label", "single frame")
        row = rows.setdefault((f["group"], label), {
            "input": f["group"], "label_source": label, "frames": 0, "registered": 0,
            "kept": 0, "not_kept": {}})
        row["frames"] += 1
        row["registered"] += int(v["registered"])
        row["kept"] += int(v["kept"])
        for kind in ([] if v["kept"] else reason_kinds(v["reason"])):
            row["not_kept"][kind] = row["not_kept"].get(kind, 0) + 1
    return list(rows.values())


def evidence_summary(labelling: list[dict]) -> dict:
    """A round's labelling in four numbers: mean confidence and alignment, kept, judged."""
    return {"mean_confidence": round(float(np.mean([v["confidence"] for v in labelling])), 4),
            "mean_alignment": round(float(np.mean([v["alignment"] for v in labelling])), 4),
            "kept": int(sum(v["kept"] for v in labelling)), "judged": len(labelling)}
