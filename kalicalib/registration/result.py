"""The result of registering one image: :class:`Registration` and its JSON form."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..ball import BALL_DIAMETER_CM, ball_position, rays
from ..camera import Camera
from ..challenge import camera_to_entry
from ..court import FEET_CM, FIBA, CourtSpec
from ..errors import InputError, as_array

UNITS_CM = {"cm": 1.0, "m": 100.0, "ft": FEET_CM}


@dataclass
class Registration:
    """The registration of one image (pixels of the original image, court cm).

    Attributes:
        status: ``"ok"`` or ``"fallback"``; ``reason`` says why a fallback happened.
        camera: K, R, T (P = K [R | T]) — the fitted camera or the fallback camera.
        homography_court_to_image: (3, 3) court (x, y, 1) cm → image (u, v, 1) px.
        homography_image_to_court: (3, 3) its inverse.
        image_size: (W, H) of the original image.
        keypoints_px: (K, 2) decoded keypoints (grid, then rims), NaN where not detected.
        scores: (K,) keypoint scores in [0, 1].
        used: (K,) keypoints given to RANSAC; inliers: (K,) its inliers.
        reprojection_error_px: RMS inlier residual of the fitted homography (NaN if none).
        confidence: in [0, 1], 0 for a fallback: mean inlier score × inlier fraction ×
            min(1, inliers / 8) × (1 − RMS residual / RANSAC threshold); a heuristic.
        distance_cm: the plausibility distance (NaN if no homography).
        timings_ms: time spent per stage.
        refinement: what the line refinement did (:meth:`Refinement.as_dict`), or None when
            it did not run.
        camera_provenance: where each camera parameter comes from —
            ``{"focal_px", "principal_point_px", "camera_centre_cm"}``, each ``{"value",
            "source", "std"}`` (:mod:`.calibrate`) — or None for a fallback.
        court: the court registered; every court coordinate is in its frame (cm).
        second_opinion: what the mirrored image's registration gave when it was asked for
            (:class:`~kalicalib.registration.Registrar`), or None.
        rescue: what an adapted model's starting weights gave when these weights fell back
            or were unsure (:class:`~kalicalib.registration.Registrar`), or None.
        choice: what the likelihood chooser saw (:mod:`.choose`): the chosen hypothesis's
            source and log-likelihood ratio, voting's, the margin to the best distant
            hypothesis, whether it switched; None with ``--no-search``.
    """

    status: str
    reason: str
    camera: Camera
    homography_court_to_image: np.ndarray
    homography_image_to_court: np.ndarray
    image_size: tuple[int, int]
    keypoints_px: np.ndarray
    scores: np.ndarray
    used: np.ndarray
    inliers: np.ndarray
    reprojection_error_px: float
    confidence: float
    distance_cm: float = float("nan")
    timings_ms: dict = field(default_factory=dict)
    refinement: dict | None = None
    camera_provenance: dict | None = None
    court: CourtSpec = FIBA
    second_opinion: str | None = None
    rescue: str | None = None
    choice: dict | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def line_alignment(self) -> float | None:
        """Share of the visible line samples on a painted ridge for the homography kept
        (the line refinement's score after when it was accepted, else before); None when the
        refinement did not run. The image's evidence alone, so it compares the registrations
        of two networks, where ``confidence`` also weighs each network's own consistency."""
        r = self.refinement
        if r is None:
            return None
        return float(r["score_after"] if r["accepted"] else r["score_before"])

    def image_to_court(self, points_px, unit: str = "cm") -> np.ndarray:
        """Floor positions of image points, e.g. players' feet.

        Args:
            points_px: (N, 2) pixels (u, v) of the original image.
            unit: ``"cm"``, ``"m"`` or ``"ft"``.
        Returns:
            (N, 2) court (x, y) in ``unit``; NaN for points at or above the horizon.
        """
        scale = unit_scale(unit)
        xy, valid = self.camera.image_to_floor(as_array(points_px, (None, 2), "points_px"))
        xy[~valid] = np.nan
        return xy / scale

    def ray(self, points_px) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays → (camera centre (3,) cm, (N, 3) unit directions), court frame."""
        return rays(self.camera, points_px)

    def image_to_plane(self, points_px, z: float, unit: str = "cm") -> np.ndarray:
        """Points of the horizontal plane at height ``z`` (in ``unit``, negative above the
        floor) seen at (N, 2) pixels → (N, 3) court (x, y, z) in ``unit``; NaN at or above
        its horizon."""
        scale = unit_scale(unit)
        xyz, valid = self.camera.image_to_plane(as_array(points_px, (None, 2), "points_px"),
                                                float(z) * scale)
        xyz[~valid] = np.nan
        return xyz / scale

    def ball_position(self, centre_px, diameter_px, diameter_cm: float = BALL_DIAMETER_CM,
                      unit: str = "cm") -> np.ndarray:
        """3-D ball centre(s) from the image centre(s) (N, 2) and apparent diameter(s) px
        (:func:`kalicalib.ball.ball_position`) → (N, 3) or (3,) court (x, y, z) in ``unit``."""
        return ball_position(self.camera, centre_px, diameter_px, diameter_cm) / unit_scale(unit)

    def court_to_image(self, points, unit: str = "cm") -> np.ndarray:
        """Pixels of court points: (N, 2) floor (x, y) or (N, 3) (x, y, z) in ``unit``.

        z points down (a ball 1 m above the floor has z = -1 m). Returns (N, 2) px, NaN for
        points behind the camera.
        """
        pts = np.asarray(points, float)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise InputError(f"points: expected shape (N, 2) or (N, 3), got {pts.shape}")
        pts = as_array(pts, (None, pts.shape[1]), "points") * unit_scale(unit)
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        return self.camera.world_to_image(pts)[0]

    def to_dict(self) -> dict:
        """JSON-ready summary: status, camera (challenge entry), homographies, keypoints."""
        keypoints = [
            {"index": int(k), "u": _num(u), "v": _num(v), "score": float(s),
             "used": bool(used), "inlier": bool(inl)}
            for k, ((u, v), s, used, inl) in enumerate(
                zip(self.keypoints_px, self.scores, self.used, self.inliers))
            if np.isfinite(u)
        ]
        return {
            "status": self.status, "reason": self.reason, "confidence": float(self.confidence),
            "court": self.court.name,
            "image_size": list(self.image_size),
            "camera": camera_to_entry(self.camera),
            "homography_court_to_image": self.homography_court_to_image.tolist(),
            "homography_image_to_court": self.homography_image_to_court.tolist(),
            "reprojection_error_px": _num(self.reprojection_error_px),
            "n_used": int(self.used.sum()), "n_inliers": int(self.inliers.sum()),
            "distance_cm": _num(self.distance_cm),
            "keypoints": keypoints,
            "refinement": self.refinement,
            "line_alignment": self.line_alignment,
            "camera_provenance": self.camera_provenance,
            "second_opinion": self.second_opinion,
            "rescue": self.rescue,
            "choice": self.choice,
            "timings_ms": {k: float(v) for k, v in self.timings_ms.items()},
        }


def _num(x) -> float | None:
    return float(x) if np.isfinite(x) else None


def unit_scale(unit: str) -> float:
    """cm per ``unit`` (``"cm"``, ``"m"`` or ``"ft"``)."""
    if unit not in UNITS_CM:
        raise InputError(f"unit: must be one of {sorted(UNITS_CM)}, got {unit!r}")
    return UNITS_CM[unit]
