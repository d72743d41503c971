"""Challenge files: ground-truth JSON and EvalAI ``predictions.json``.

Ground truth: a JSON list; element 0 may be ``{"width": 960, "height": 540}``; every other
element is one view with flat lists ``P`` (12, row-major), ``K`` (9), ``R`` (9), ``T`` (3),
``C``, ``kc``, ``Pinv``, ``Kinv`` and ``width``/``height``. Predictions: one dict per image,
in ground-truth order, with ``T, K, kc, R, C, P, Pinv, Kinv``; an empty dict is a missing
prediction.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .errors import InputError, KalicalibError
from .files import load_json, quoted, write_json

CHALLENGE_SIZE = (960, 540)  # (width, height) px of the challenge's images
MAX_IMAGE_SIDE = 100_000  # px; a larger header size is an error, not a camera


def flat_numbers(entry: dict, key: str, n: int, where: str) -> np.ndarray:
    """``entry[key]`` as ``n`` finite floats (any nesting, row-major), else InputError."""
    try:
        values = np.asarray(entry[key], dtype=float).ravel()
    except KeyError:
        raise InputError(f"{where}: missing key {key!r}") from None
    except (TypeError, ValueError):
        raise InputError(f"{where}: {key!r} is not a list of numbers") from None
    if values.size != n:
        raise InputError(f"{where}: {key!r} must hold {n} numbers, got {values.size}")
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InputError(f"{where}: {key!r} holds non-finite values at positions "
                         f"{bad.tolist()} ({', '.join(str(values[i]) for i in bad[:3])})")
    return values


def image_size_from_entry(entry: dict, default, where: str) -> tuple[int, int]:
    """(width, height) of a challenge element (``default`` when it has none): whole numbers
    of pixels in [1, :data:`MAX_IMAGE_SIDE`], else InputError."""
    if "width" not in entry or "height" not in entry:
        return default
    size = []
    for key in ("width", "height"):
        value = flat_numbers(entry, key, 1, where)[0]
        if not (1 <= value <= MAX_IMAGE_SIDE and value == round(value)):
            raise InputError(f"{where}: {key!r} must be a whole number of pixels in "
                             f"[1, {MAX_IMAGE_SIDE}], got {value:g}")
        size.append(int(value))
    return size[0], size[1]


def camera_from_entry(entry, where: str, default_size=CHALLENGE_SIZE) -> Camera:
    """A :class:`Camera` from one challenge element: K, R, T when present, else ``P``."""
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected an object, got {type(entry).__name__}")
    size = image_size_from_entry(entry, default_size, where)
    try:
        if all(k in entry for k in ("K", "R", "T")):
            kc = flat_numbers(entry, "kc", 5, where) if "kc" in entry else np.zeros(5)
            return Camera(K=flat_numbers(entry, "K", 9, where).reshape(3, 3),
                          R=flat_numbers(entry, "R", 9, where).reshape(3, 3),
                          T=flat_numbers(entry, "T", 3, where), kc=kc, image_size=size)
        return Camera.from_projection(flat_numbers(entry, "P", 12, where).reshape(3, 4), size)
    except KalicalibError as exc:
        if str(exc).startswith(where):
            raise
        raise type(exc)(f"{where}: {exc}") from None


def _split_header(data, path) -> tuple[tuple[int, int], list, int]:
    """(size, views, index in the file of the first view)."""
    if not isinstance(data, list):
        raise InputError(f"{quoted(path)}: expected a JSON list, got {type(data).__name__}")
    if data and isinstance(data[0], dict) and "P" not in data[0] and "width" in data[0]:
        return image_size_from_entry(data[0], CHALLENGE_SIZE, f"{quoted(path)}[0]"), data[1:], 1
    if not data:
        raise InputError(f"{quoted(path)}: holds no views")
    return CHALLENGE_SIZE, data, 0


def read_ground_truth(path) -> tuple[tuple[int, int], list[Camera]]:
    """Read a ground-truth file → ((width, height), cameras in file order).

    Errors name the element by its index in the file (the size header is element 0)."""
    size, views, first = _split_header(load_json(path, "ground truth"), path)
    if not views:
        raise InputError(f"{quoted(path)}: holds no views")
    return size, [camera_from_entry(v, f"{quoted(path)}[{first + i}]", size)
                  for i, v in enumerate(views)]


def read_ground_truth_P(path) -> tuple[tuple[int, int], np.ndarray]:
    """Read a ground-truth file's ``P`` matrices only → ((width, height), (N, 3, 4))."""
    size, views, first = _split_header(load_json(path, "ground truth"), path)
    if not views:
        raise InputError(f"{quoted(path)}: holds no views")
    return size, np.stack([flat_numbers(v, "P", 12, f"{quoted(path)}[{first + i}]").reshape(3, 4)
                           if isinstance(v, dict) else _not_object(path, first + i, v)
                           for i, v in enumerate(views)])


def _not_object(path, i, value):
    raise InputError(f"{quoted(path)}[{i}]: expected an object, got {type(value).__name__}")


def read_predictions_P(path) -> np.ndarray:
    """Read an EvalAI predictions file → (N, 3, 4) with NaN rows for missing predictions."""
    data = load_json(path, "predictions")
    if not isinstance(data, list):
        raise InputError(f"{quoted(path)}: expected a JSON list, got {type(data).__name__}")
    out = np.full((len(data), 3, 4), np.nan)
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            _not_object(path, i, entry)
        if entry.get("P") in (None, []):
            continue
        out[i] = flat_numbers(entry, "P", 12, f"{quoted(path)}[{i}]").reshape(3, 4)
    return out


def camera_to_entry(camera: Camera) -> dict:
    """One prediction in the EvalAI format (flat float lists)."""
    P = camera.P
    entry = {
        "T": camera.T, "K": camera.K, "kc": camera.kc, "R": camera.R, "C": camera.C,
        "P": P, "Pinv": np.linalg.pinv(P), "Kinv": np.linalg.inv(camera.K),
    }
    out = {k: [float(x) for x in np.ravel(v)] for k, v in entry.items()}
    if camera.image_size is not None:
        out["width"], out["height"] = [float(camera.image_size[0])], [float(camera.image_size[1])]
    return out


def write_predictions(path, cameras: list[Camera | None]) -> None:
    """Write ``predictions.json``: one entry per image, ``{}`` where a camera is missing."""
    write_json(path, [{} if cam is None else camera_to_entry(cam) for cam in cameras])


def write_ground_truth(path, cameras: list[Camera], size=CHALLENGE_SIZE) -> None:
    """Write a ground-truth file in the challenge layout (size header, then one view each)."""
    write_json(path, [{"width": size[0], "height": size[1]}] + [camera_to_entry(c) for c in cameras])
