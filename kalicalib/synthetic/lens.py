"""Radial lens distortion of a rendered pinhole image, exact to the camera's ``kc``.

For every output (distorted) pixel the source pinhole pixel is ``undistort(p)``; it is
computed with ``cv2.undistortPoints`` on a coarse grid (every 8 px) and interpolated
bilinearly (``cv2.resize``), which is smooth to well below a pixel. The pinhole image is rendered on a canvas
that covers the whole source region, so barrel distortion does not bring in black borders.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import Camera

_STEP = 8
_MAX_CANVAS_FACTOR = 3.0


def _coarse_map(camera: Camera) -> np.ndarray:
    """Pinhole pixels of a grid every ``_STEP`` px, one cell beyond the image on each side.

    cv2.resize by the integer factor ``_STEP`` samples coarse cell j at pixel
    ``_STEP·j + (_STEP − 1)/2``; the extra cells keep border pixels interpolated, not clamped.
    """
    w, h = camera.image_size
    off = (_STEP - 1) / 2 - _STEP
    nx, ny = -(-w // _STEP) + 2, -(-h // _STEP) + 2
    xx, yy = np.meshgrid(off + _STEP * np.arange(nx), off + _STEP * np.arange(ny))
    pts = np.stack([xx.ravel(), yy.ravel()], 1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(pts, camera.K, camera.kc, P=camera.K)
    return und.reshape(ny, nx, 2).astype(np.float32)


def _full_map(coarse: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    ny, nx = coarse.shape[:2]
    full = cv2.resize(coarse, (nx * _STEP, ny * _STEP), interpolation=cv2.INTER_LINEAR)
    return full[_STEP:_STEP + h, _STEP:_STEP + w]


def pinhole_canvas(camera: Camera) -> tuple[Camera, np.ndarray]:
    """The pinhole camera of a canvas covering the source region of every distorted pixel,
    and the (H, W, 2) map from distorted pixels into that canvas."""
    w, h = camera.image_size
    coarse = _coarse_map(camera)
    lim_w, lim_h = _MAX_CANVAS_FACTOR * w, _MAX_CANVAS_FACTOR * h
    lo = coarse.reshape(-1, 2).min(axis=0)  # the coarse grid reaches a cell past the image
    hi = coarse.reshape(-1, 2).max(axis=0)
    x0 = float(np.clip(np.floor(lo[0]) - 2, -lim_w, 0))
    y0 = float(np.clip(np.floor(lo[1]) - 2, -lim_h, 0))
    x1 = float(np.clip(np.ceil(hi[0]) + 3, w, w + lim_w))
    y1 = float(np.clip(np.ceil(hi[1]) + 3, h, h + lim_h))
    size = (int(x1 - x0), int(y1 - y0))
    canvas_cam = camera.without_distortion().cropped(x0, y0, size)
    return canvas_cam, _full_map(coarse - np.array([x0, y0], np.float32), (w, h))


def distort(image: np.ndarray, mask: np.ndarray, pinhole_map: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Resample the pinhole canvas (and its mask, nearest) into the distorted image."""
    out = cv2.remap(image, pinhole_map, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out_mask = cv2.remap(mask, pinhole_map, None, cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=255)
    return out, out_mask
