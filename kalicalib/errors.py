"""Errors, input checks and atomic file output shared by the whole package.

Every failure a user can cause is a :class:`KalicalibError`; the CLI prints its message as
one line and exits non-zero. Shape checks live in :func:`as_array` so that each public
function validates its inputs in one call instead of repeating blocks of checks.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np


class KalicalibError(Exception):
    """A failure caused by the input: the message names the input and what was wrong."""


class InputError(KalicalibError):
    """A missing, unreadable or malformed input file or argument."""


class DegenerateGeometryError(KalicalibError):
    """Geometry without a unique answer: collinear points, camera on the floor plane, ..."""


def check_config(checks: Sequence[tuple[bool, str]], where: str) -> None:
    """Raise ``InputError("<where>: <message>")`` for the first ``(ok, message)`` not ok."""
    for ok, message in checks:
        if not ok:
            raise InputError(f"{where}: {message}")


def as_array(value, shape: Sequence[int | None], name: str, dtype=np.float64) -> np.ndarray:
    """Convert ``value`` to a finite array of ``shape`` (``None`` = any size) or raise.

    Example: ``as_array(pts, (None, 2), "points_px")`` accepts an (N, 2) array.
    """
    try:
        array = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot be read as numbers ({exc})") from None
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape)
    ):
        want_text = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name}: expected shape {want_text}, got {tuple(array.shape)}")
    if np.issubdtype(array.dtype, np.floating) and not np.all(np.isfinite(array)):
        raise InputError(f"{name}: contains NaN or infinite values")
    return array


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` only on success.

    A crash or exception leaves no half-written output behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path, "wb") as handle:
        handle.write(data)
