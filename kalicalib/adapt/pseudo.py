"""Pseudo-labels: a registration the image's own evidence confirms, kept as a training label.

A registration is kept when every check passes:

- it is ``ok`` (a fit that passed the camera box, floor-scale and focal checks) and its line
  refinement was accepted;
- its ``confidence`` (line alignment × keypoint support × agreement of the hypotheses,
  :mod:`kalicalib.registration.postprocess`) reaches ``min_confidence``;
- the final camera's floor homography, scored again against the painted lines of the image
  within ``radius_px`` (:meth:`~kalicalib.registration.refine.LineSearch.score`), reaches
  ``min_alignment`` over at least ``min_samples`` visible line samples — the check a wrong
  camera cannot pass, whatever produced it;
- in a video, it agrees with the kept registrations of its neighbouring samples of the same
  shot (:func:`neighbour_agreement`), when there are any.

A video registrar's camera of a frame (:mod:`kalicalib.adapt.video`) is kept when it is not
a fallback and passes the same line check on the frame (:func:`judge_tracked`): its
keyframes were judged by the registrar, tracking and the shot camera by their own checks.

The thresholds were chosen on the project's own rendered evaluation frames, never on a
user's footage: ``benchmarks/tune_pseudo_labels.py`` (results in
``benchmarks/results/pseudo_labels.json``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..court import FIBA, CourtSpec
from ..errors import check_config
from ..metric import per_image_errors_cm
from ..registration.refine import LineSearch, RefineConfig


@dataclass(frozen=True)
class PseudoLabelConfig:
    min_confidence: float = 0.5
    min_alignment: float = 0.9  # share of visible line samples on a ridge within radius_px
    radius_px: float = 2.0  # at 960 px wide
    min_samples: int = 40  # visible line samples: fewer cannot confirm a camera
    neighbour_cm: float = 100.0  # video: official-metric distance to a kept neighbour

    def __post_init__(self):
        check_config([(0 <= self.min_confidence <= 1 and 0 <= self.min_alignment <= 1,
                       "min_confidence and min_alignment must lie in [0, 1]"),
                      (self.radius_px > 0, f"radius_px must be > 0, got {self.radius_px}"),
                      (self.min_samples >= 1, f"min_samples must be ≥ 1, got {self.min_samples}")],
                     "PseudoLabelConfig")


@dataclass
class Verdict:
    """Whether a registration is kept as a label, and the evidence it was judged on."""

    kept: bool
    reason: str  # why it was not kept ("" when kept)
    confidence: float
    alignment: float  # of the final camera's floor homography, within radius_px
    samples: int  # visible line samples behind ``alignment``

    def as_dict(self) -> dict:
        return {"kept": self.kept, "reason": self.reason, "confidence": round(self.confidence, 4),
                "alignment": round(self.alignment, 4), "samples": self.samples}


def line_alignment(image_bgr: np.ndarray, H_court_to_image: np.ndarray, radius_px: float,
                   court: CourtSpec = FIBA) -> tuple[float, int]:
    """(share of visible line samples with a painted ridge within ``radius_px`` at 960 px
    wide, visible samples) of a floor homography in this image."""
    search = LineSearch(image_bgr, court, RefineConfig())
    return search.score(H_court_to_image / H_court_to_image[2, 2], radius_px)


def judge(registration, image_bgr: np.ndarray, config: PseudoLabelConfig = PseudoLabelConfig(),
          court: CourtSpec = FIBA) -> Verdict:
    """The :class:`Verdict` on one :class:`~kalicalib.registration.result.Registration`."""
    confidence = float(registration.confidence)
    if not registration.ok:
        return Verdict(False, f"fallback ({registration.reason.split(':')[0]})", confidence,
                       0.0, 0)
    alignment, samples = line_alignment(image_bgr, registration.camera.floor_homography,
                                        config.radius_px, court)
    refined = bool((registration.refinement or {}).get("accepted", False))
    reason = rejection(refined, confidence, alignment, samples, config)
    return Verdict(not reason, reason, confidence, float(alignment), int(samples))


def judge_tracked(tracked, image_bgr: np.ndarray,
                  config: PseudoLabelConfig = PseudoLabelConfig(), court: CourtSpec = FIBA
                  ) -> Verdict:
    """The :class:`Verdict` on a video registrar's camera of one frame
    (:class:`~kalicalib.adapt.video.TrackedFrame`): the frame's own painted lines decide."""
    confidence = float(tracked.confidence)
    if tracked.source == "fallback":
        return Verdict(False, "fallback (no camera from the video registrar)", confidence,
                       0.0, 0)
    alignment, samples = line_alignment(image_bgr, tracked.camera.floor_homography,
                                        config.radius_px, court)
    reason = line_rejection(alignment, samples, config)
    return Verdict(not reason, reason, confidence, float(alignment), int(samples))


def line_rejection(alignment: float, samples: int,
                   config: PseudoLabelConfig = PseudoLabelConfig()) -> str:
    """Why this line evidence does not confirm a camera ("" when it does)."""
    if samples < config.min_samples:
        return f"{samples} line samples visible < {config.min_samples}"
    if alignment < config.min_alignment:
        return f"line alignment {alignment:.2f} < {config.min_alignment}"
    return ""


def reason_kinds(reason: str) -> list[str]:
    """The kinds of a rejection, its figures left out ("line alignment 0.62 < 0.9" →
    "line alignment < 0.9"), for counting."""
    kinds = []
    for part in filter(None, reason.split("; ")):
        if "<" in part:
            left, right = part.split("<", 1)
            left = " ".join(w for w in left.split() if not w.replace(".", "").isdigit())
            part = f"{left} < {right.strip()}"
        kinds.append(part)
    return kinds


def rejection(refined: bool, confidence: float, alignment: float, samples: int,
              config: PseudoLabelConfig = PseudoLabelConfig()) -> str:
    """Why an ``ok`` registration with this evidence is not kept ("" when it is)."""
    reasons = []
    if not refined:
        reasons.append("line refinement not accepted")
    if confidence < config.min_confidence:
        reasons.append(f"confidence {confidence:.2f} < {config.min_confidence}")
    reasons.append(line_rejection(alignment, samples, config))
    return "; ".join(filter(None, reasons))


def neighbour_agreement(P: np.ndarray, neighbours_P: list[np.ndarray], image_size,
                        config: PseudoLabelConfig = PseudoLabelConfig()) -> bool:
    """Whether camera ``P`` (3, 4) lies within ``neighbour_cm`` (official metric) of at least
    one kept neighbour of the same shot; True when there is none to compare with."""
    if not neighbours_P:
        return True
    distances = per_image_errors_cm(np.repeat(P[None], len(neighbours_P), 0),
                                    np.stack(neighbours_P), *image_size)
    return bool(np.nanmin(distances) <= config.neighbour_cm)


__all__ = ["PseudoLabelConfig", "Verdict", "judge", "judge_tracked", "line_alignment",
           "line_rejection", "neighbour_agreement", "reason_kinds", "rejection"]
