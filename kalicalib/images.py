"""Image files: reading with clear errors, writing atomically. Arrays are BGR uint8."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError, atomic_write_bytes

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) BGR uint8; missing or corrupt files raise InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: image not found")
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise InputError(f"{path}: not a readable image")
    return image


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Encode by the suffix of ``path`` and write atomically."""
    path = Path(path)
    suffix = path.suffix.lower() or ".png"
    ok, buffer = cv2.imencode(suffix, image)
    if not ok:
        raise InputError(f"{path}: cannot encode an image as {suffix}")
    atomic_write_bytes(path, buffer.tobytes())
