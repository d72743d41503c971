"""Errors and input validation shared by the whole package.

Every failure a user can cause is a :class:`KalicalibError`; the CLI prints its message as
one line and exits non-zero. Shape checks live in :func:`as_array` and config checks in
:func:`check_config`, so that each public function validates its inputs in one call
instead of repeating blocks of checks. :func:`optional_import` names the extra to install
when an optional dependency is missing.
"""

from __future__ import annotations

import dataclasses
import importlib
from types import ModuleType
from typing import Sequence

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


def from_mapping(cls, values, where: str):
    """``cls(**values)`` for a dataclass ``cls``; an unknown key, a non-mapping or a value
    the class rejects raises ``InputError("<where>: ...")`` listing the known keys."""
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise InputError(f"{where}: must be a mapping, got {type(values).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(f"{where}: unknown keys {unknown} (known: {sorted(known)})")
    try:
        return cls(**values)
    except (TypeError, ValueError, KalicalibError) as exc:
        message = str(exc)
        raise InputError(message if message.startswith(where) else f"{where}: {message}") from None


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


def optional_import(module: str, extra: str) -> ModuleType:
    """Import an optional dependency, or raise an InputError naming the extra that has it.

    Example: ``ort = optional_import("onnxruntime", "onnx")``.
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(f"{module} is not installed: pip install 'kalicalib[{extra}]'") from None
