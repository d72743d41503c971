"""Files: atomic writes, JSON and image reading/writing with one-line errors.

Every output goes through :func:`atomic_output` (a temporary file beside the target,
renamed onto it on success), so a crash never leaves a half-written file. Images are
(H, W, 3) BGR uint8 arrays, OpenCV's order.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from .errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
_UMASK = os.umask(0o022)  # read once (reading it means setting it), then restored
os.umask(_UMASK)


def natural_key(path: str | os.PathLike) -> list:
    """Sort key that orders 2.png before 10.png."""
    return [int(part) if part.isdigit() else part.lower()
            for part in re.split(r"(\d+)", str(path))]


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` only on success.

    A crash or exception leaves no half-written output behind. The file gets the
    permissions ``open`` would give it (mkstemp's are owner-only).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path, "wb") as handle:
        handle.write(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_output(path) as handle:
        handle.write(text)


def load_json(path: str | os.PathLike, what: str = "file"):
    """Parse a JSON file; a missing, unreadable or invalid file raises InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} not found")
    try:
        with open(path) as handle:
            return json.load(handle)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc})") from None


def write_json(path: str | os.PathLike, data) -> None:
    """Write JSON atomically (temporary file + rename)."""
    with atomic_output(path) as handle:
        json.dump(data, handle)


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
