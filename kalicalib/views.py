"""Challenge-style views: a crop resampled to a fixed size at a chosen floor resolution.

The DeepSportRadar challenge cuts each 960×540 view from a raw frame at 40–120 px per metre
measured at a random court point; ``K' = A K`` with ``A`` a scale + translation, R and T
unchanged. Both the real dataset pipeline and the synthetic engine cut views here.

Resolution convention: px per metre is measured at the court point along the court x axis
(the image length of a 1 m floor segment centred on the point, parallel to the sidelines).
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera, crop_scale_matrix, resize_matrix
from .court import FIBA, CourtSpec
from .errors import DegenerateGeometryError, as_array


def px_per_m_at(camera: Camera, point_cm) -> float:
    """Image length in px of a 1 m segment along court x centred on floor ``point_cm`` (2,)."""
    x, y = as_array(point_cm, (2,), "point_cm")
    ends, ok = camera.court_to_image(np.array([[x - 50.0, y], [x + 50.0, y]]))
    if not ok.all():
        raise DegenerateGeometryError(f"court point ({x:.0f}, {y:.0f}) cm is behind the camera")
    return float(np.linalg.norm(ends[1] - ends[0]))


def crop_matrix(camera: Camera, point_cm, px_per_m: float,
                out_size: tuple[int, int]) -> np.ndarray:
    """(3, 3) pixel map of the view centred on floor ``point_cm`` at ``px_per_m`` there."""
    x, y = as_array(point_cm, (2,), "point_cm")
    scale = px_per_m / px_per_m_at(camera, (x, y))
    (u, v), = camera.court_to_image(np.array([[x, y]]))[0]
    w, h = out_size
    # crop_scale_matrix maps u → s (u − x0 + 0.5) − 0.5; put the point on the view centre
    x0 = u + 0.5 - w / (2 * scale)
    y0 = v + 0.5 - h / (2 * scale)
    return crop_scale_matrix(x0, y0, scale)


def cut_view(image: np.ndarray, camera: Camera, A: np.ndarray, out_size: tuple[int, int],
             border_bgr=(0, 0, 0)) -> tuple[np.ndarray, Camera]:
    """Resample ``image`` through ``A`` into an ``out_size`` view; returns (view, its camera).

    Strong downscales first go down a Gaussian pyramid (``cv2.pyrDown``: level pixel u' sits
    at source pixel 2u'), so thin court lines do not alias away; the camera stays exact.
    """
    src, A_src = image, np.asarray(A, float)
    while A_src[0, 0] <= 0.5 and min(src.shape[:2]) > 16:
        src = cv2.pyrDown(src)
        A_src = A_src @ np.diag([2.0, 2.0, 1.0])
    view = cv2.warpAffine(src, A_src[:2], out_size, flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border_bgr)
    return view, camera.transformed(A, out_size)


def resize_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` resized to ``size`` (W, H): area averaging when both axes shrink, else bilinear.

    Training inputs and the registrar's inputs both come through here, so the network sees
    the same resampling at inference as in training.
    """
    h, w = image.shape[:2]
    if (w, h) == tuple(size):
        return image
    shrink = size[0] < w and size[1] < h
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA if shrink
                      else cv2.INTER_LINEAR)


def resize_frame(image: np.ndarray, camera: Camera,
                 size: tuple[int, int]) -> tuple[np.ndarray, Camera]:
    """Resize an image to ``size`` (W, H) and update its camera (:func:`resize_matrix`)."""
    h, w = image.shape[:2]
    if (w, h) == tuple(size):
        return image, camera
    return resize_image(image, size), camera.transformed(resize_matrix((w, h), size), tuple(size))


def visible_sideline_x_range(camera: Camera, court: CourtSpec = FIBA,
                             step_cm: float = 10.0) -> tuple[float, float] | None:
    """x-range (cm) of the far sideline (y = 0) that the camera's full image shows, or None."""
    if camera.image_size is None:
        raise DegenerateGeometryError("visible_sideline_x_range: the camera has no image_size")
    xs = np.arange(0.0, court.length_cm + step_cm / 2, step_cm)
    pts, ok = camera.court_to_image(np.column_stack([xs, np.zeros_like(xs)]))
    w, h = camera.image_size
    with np.errstate(invalid="ignore"):
        ok &= (pts[:, 0] >= 0) & (pts[:, 0] <= w - 1) & (pts[:, 1] >= 0) & (pts[:, 1] <= h - 1)
    if not ok.any():
        return None
    return float(xs[ok].min()), float(xs[ok].max())


def recentred(camera: Camera, court: CourtSpec, source_court: CourtSpec = FIBA) -> Camera:
    """A camera of a ``source_court`` arena moved by half the courts' size difference, so it
    faces the centre of ``court`` as it faced its own (the same camera when the sizes match)."""
    shift_cm = np.array([(court.length_cm - source_court.length_cm) / 2,
                         (court.width_cm - source_court.width_cm) / 2, 0.0])
    if not np.any(shift_cm):
        return camera
    return Camera(K=camera.K, R=camera.R, T=camera.T - camera.R @ shift_cm, kc=camera.kc,
                  image_size=camera.image_size)
