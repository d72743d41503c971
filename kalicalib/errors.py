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
import types
import typing
from types import ModuleType
from typing import Sequence

import numpy as np


class KalicalibError(Exception):
    """A failure caused by the input: the message names the input and what was wrong."""


class InputError(KalicalibError):
    """A missing, unreadable or malformed input file or argument."""


class DegenerateGeometryError(KalicalibError):
    """Geometry without a unique answer: collinear points, camera on the floor plane, ..."""


def one_line(detail, limit: int = 200) -> str:
    """A foreign exception (or text) as one short line, for the end of an error message."""
    text = " ".join(str(detail).split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def printable(text) -> str:
    """``text`` with every control character (ESC, a newline, …) written as its escape, so
    that a message naming a hostile file name stays one line and cannot drive the terminal."""
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii")
                   for ch in str(text))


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
    hints = typing.get_type_hints(cls)
    for key, value in values.items():
        if not _fits(value, hints.get(key, typing.Any)):
            hint = " (YAML reads 1e-4 as text: write 1.0e-4)" if _numeric_text(value) else ""
            raise InputError(f"{where}: {key} must be {_type_name(hints[key])}, got {value!r}"
                             f"{hint}")
    try:
        return cls(**values)
    except (TypeError, ValueError, KalicalibError) as exc:
        message = str(exc)
        if message.startswith(where):
            raise InputError(message) from None
        section = where.split()[-1]  # "config optim" + "optim: lr ..." → "config optim: lr ..."
        message = message.removeprefix(f"{section}: ").removeprefix(f"{section}.")
        raise InputError(f"{where}: {message}") from None


def _fits(value, hint) -> bool:
    """Whether a config value (as YAML or JSON gives it) fits a field's type hint."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is typing.Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if origin in (tuple, list):
        if not isinstance(value, (tuple, list)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(map(_fits, value, args))
        return all(_fits(v, args[0] if args else typing.Any) for v in value)
    return isinstance(value, hint) if isinstance(hint, type) else True


def _type_name(hint) -> str:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "null"
    return getattr(hint, "__name__", str(hint)) if not typing.get_args(hint) else str(hint)


def _numeric_text(value) -> bool:
    try:
        return isinstance(value, str) and float(value) == float(value)
    except ValueError:
        return False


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


def optional_import(module: str, requirement: str) -> ModuleType:
    """Import a dependency that is optional, or not installed everywhere, or raise an
    InputError that says what to install.

    Example: ``ort = optional_import("onnxruntime", "kalicalib[onnx]")``.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = exc.name or module
        raise InputError(f"{missing} is not installed: pip install '{requirement}'") from None
