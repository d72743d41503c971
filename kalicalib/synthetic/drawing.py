"""Drawing 3-D planar and polygonal elements into a pinhole image, with an occlusion mask.

Every element drawn here hides the floor: its pixels are set to 255 in ``Target.mask``.
Polygons are clipped against the camera's near plane before projection, so elements that
reach behind the camera are drawn correctly. Projection ignores lens distortion: the
renderer draws a pinhole image and distorts it afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera

NEAR_CM = 10.0
_SHIFT = 4


@dataclass
class Target:
    """The image being drawn (H, W, 3) BGR uint8, the mask (H, W) uint8 and its camera."""

    image: np.ndarray
    mask: np.ndarray
    camera: Camera

    @property
    def size(self) -> tuple[int, int]:
        return self.image.shape[1], self.image.shape[0]


def clip_near(points_cm: np.ndarray, camera: Camera) -> np.ndarray:
    """Clip a closed 3-D polygon (N, 3) to the half-space in front of the camera (camera z)."""
    cam = points_cm @ camera.R.T + camera.T
    out = []
    n = len(cam)
    for i in range(n):
        a, b = cam[i], cam[(i + 1) % n]
        a_in, b_in = a[2] >= NEAR_CM, b[2] >= NEAR_CM
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR_CM - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def project_polygon(points_cm: np.ndarray, camera: Camera) -> np.ndarray | None:
    """Pinhole pixels (M, 2) of a 3-D polygon clipped to the near plane, or None if behind."""
    cam = clip_near(np.asarray(points_cm, float), camera)
    if len(cam) < 3:
        return None
    uv = cam @ camera.K.T
    return uv[:, :2] / uv[:, 2:3]


def _fixed(px: np.ndarray) -> np.ndarray:
    return np.round(px * (1 << _SHIFT)).astype(np.int32)


def _roi(px: np.ndarray, size) -> tuple[int, int, int, int] | None:
    w, h = size
    x0 = max(0, int(np.floor(px[:, 0].min())) - 1)
    y0 = max(0, int(np.floor(px[:, 1].min())) - 1)
    x1 = min(w, int(np.ceil(px[:, 0].max())) + 2)
    y1 = min(h, int(np.ceil(px[:, 1].max())) + 2)
    return None if x1 <= x0 or y1 <= y0 else (x0, y0, x1, y1)


def fill_polygon(target: Target, points_cm: np.ndarray, colour, alpha: float = 1.0,
                 occludes: bool = True) -> None:
    """Fill a 3-D polygon with a flat colour (``alpha`` < 1 blends, e.g. glass, shadows)."""
    px = project_polygon(points_cm, target.camera)
    if px is None:
        return
    roi = _roi(px, target.size)
    if roi is None:
        return
    pts = _fixed(px)
    if alpha >= 1.0:
        cv2.fillPoly(target.image, [pts], colour, cv2.LINE_AA, _SHIFT)
    else:
        x0, y0, x1, y1 = roi
        sub = target.image[y0:y1, x0:x1]
        layer = sub.copy()
        cv2.fillPoly(layer, [pts - _fixed(np.array([[x0, y0]]))], colour, cv2.LINE_AA, _SHIFT)
        cv2.addWeighted(layer, alpha, sub, 1 - alpha, 0, dst=sub)
    if occludes:
        cv2.fillPoly(target.mask, [pts], 255, cv2.LINE_8, _SHIFT)


def fill_polygons(target: Target, polygons: list[np.ndarray], colours: list) -> None:
    """Opaque 3-D polygons drawn in order (later ones on top), projected in one go."""
    cam_pts = np.concatenate(polygons) @ target.camera.R.T + target.camera.T
    if np.any(cam_pts[:, 2] < NEAR_CM):
        for poly, colour in zip(polygons, colours):
            fill_polygon(target, poly, colour)
        return
    uv = cam_pts @ target.camera.K.T
    px = uv[:, :2] / uv[:, 2:3]
    if _roi(px, target.size) is None:
        return
    pieces = np.split(_fixed(px), np.cumsum([len(p) for p in polygons])[:-1])
    for piece, colour in zip(pieces, colours):
        cv2.fillPoly(target.image, [piece], colour, cv2.LINE_AA, _SHIFT)
    cv2.fillPoly(target.mask, pieces, 255, cv2.LINE_8, _SHIFT)


def draw_polyline(target: Target, points_cm: np.ndarray, colour, width_cm: float,
                  min_px: int = 1) -> None:
    """A 3-D polyline whose thickness is ``width_cm`` seen at its middle point's depth."""
    draw_polylines(target, [points_cm], colour, width_cm, min_px)


def draw_polylines(target: Target, polylines: list[np.ndarray], colour, width_cm: float,
                   min_px: int = 1) -> None:
    """Several 3-D polylines of one colour and width (skipped if any point is behind)."""
    cam = np.concatenate(polylines) @ target.camera.R.T + target.camera.T
    if np.any(cam[:, 2] < NEAR_CM):
        return
    uv = cam @ target.camera.K.T
    px = uv[:, :2] / uv[:, 2:3]
    if _roi(px, target.size) is None:
        return
    depth = float(np.median(cam[:, 2]))
    thick = max(min_px, int(round(width_cm * target.camera.K[0, 0] / depth)))
    pieces = np.split(_fixed(px), np.cumsum([len(p) for p in polylines])[:-1])
    cv2.polylines(target.image, pieces, False, colour, thick, cv2.LINE_AA, _SHIFT)
    cv2.polylines(target.mask, pieces, False, 255, thick, cv2.LINE_8, _SHIFT)


def _texture_to_roi(camera: Camera, texture_hw, origin, u, v, roi_origin) -> np.ndarray:
    """(3, 3) texture pixel → pixel of the ROI starting at ``roi_origin`` (x0, y0), for the
    texture spanning the 3-D parallelogram ``origin + s u + t v`` (pixel centres at +0.5)."""
    h, w = texture_hw
    world_from_tex = np.zeros((4, 3))
    world_from_tex[:3, 0] = u / w
    world_from_tex[:3, 1] = v / h
    world_from_tex[:3, 2] = origin + 0.5 * (u / w + v / h)
    world_from_tex[3, 2] = 1.0
    x0, y0 = roi_origin
    return np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ (camera.P @ world_from_tex)


def warp_plane(target: Target, texture: np.ndarray, origin_cm, u_cm, v_cm,
               polygon_cm: np.ndarray | None = None, occludes: bool = True,
               border=cv2.BORDER_CONSTANT) -> None:
    """Map ``texture`` (h, w, 3) onto the 3-D parallelogram ``origin + s u + t v``.

    Texture pixel (j, i) sits at ``s = (j + 0.5) / w``, ``t = (i + 0.5) / h``; ``u_cm`` and
    ``v_cm`` (3,) span the whole texture. ``polygon_cm`` (N, 3) limits the drawn region
    (default: the parallelogram); beyond the texture, ``border`` decides (REPLICATE extends).
    """
    origin, u, v = (np.asarray(a, float) for a in (origin_cm, u_cm, v_cm))
    h, w = texture.shape[:2]
    if polygon_cm is None:
        polygon_cm = np.array([origin, origin + u, origin + u + v, origin + v])
    px = project_polygon(polygon_cm, target.camera)
    if px is None:
        return
    roi = _roi(px, target.size)
    if roi is None:
        return
    x0, y0, x1, y1 = roi
    H = _texture_to_roi(target.camera, (h, w), origin, u, v, (x0, y0))
    patch = cv2.warpPerspective(texture, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                borderMode=border)
    sel = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillPoly(sel, [_fixed(px - [x0, y0])], 255, cv2.LINE_8, _SHIFT)
    cv2.copyTo(patch, sel, target.image[y0:y1, x0:x1])
    region = target.mask[y0:y1, x0:x1]
    if occludes:
        cv2.bitwise_or(region, sel, dst=region)
    else:
        cv2.bitwise_and(region, cv2.bitwise_not(sel), dst=region)


def blend_plane(target: Target, texture: np.ndarray, origin_cm, u_cm, v_cm, alpha: float) -> None:
    """Blend ``texture`` mapped like :func:`warp_plane` at ``alpha`` over visible floor only
    (mask 0), e.g. a reflection in a glossy floor; the mask is left unchanged."""
    origin, u, v = (np.asarray(a, float) for a in (origin_cm, u_cm, v_cm))
    px = project_polygon(np.array([origin, origin + u, origin + u + v, origin + v]),
                         target.camera)
    if px is None:
        return
    roi = _roi(px, target.size)
    if roi is None:
        return
    x0, y0, x1, y1 = roi
    H = _texture_to_roi(target.camera, texture.shape[:2], origin, u, v, (x0, y0))
    patch = cv2.blur(cv2.warpPerspective(texture, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR),
                     (3, 3))
    sel = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillPoly(sel, [_fixed(px - [x0, y0])], 255, cv2.LINE_8, _SHIFT)
    sel[target.mask[y0:y1, x0:x1] != 0] = 0
    region = target.image[y0:y1, x0:x1]
    mixed = cv2.addWeighted(patch, alpha, region, 1 - alpha, 0)
    cv2.copyTo(mixed, sel, region)
