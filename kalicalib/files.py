"""Files: atomic writes, JSON and image reading/writing with one-line errors.

Every output goes through :func:`atomic_output` (a temporary file beside the target,
renamed onto it on success), so a crash never leaves a half-written file. Images are
(H, W, 3) BGR uint8 arrays, OpenCV's order.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import tempfile
import warnings
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
from PIL import Image

from .errors import InputError, one_line

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
TMP_PREFIX = ".kalicalib-"  # every temporary file this package writes starts so …
TMP_SUFFIX = ".tmp"  # … and ends so: only these are ever removed as stale
MAX_IMAGE_PIXELS = 50_000_000  # images larger than this (an 8K frame is 33 million) are
# refused from their header, before decoding: 400 million took 38 s and 9.4 GB
LOCK_NAME = ".kalicalib.lock"
_UMASK = os.umask(0o022)  # read once (reading it means setting it), then restored
os.umask(_UMASK)


def natural_key(path: str | os.PathLike) -> list:
    """Sort key that orders 2.png before 10.png."""
    return [int(part) if part.isdigit() else part.lower()
            for part in re.split(r"(\d+)", str(path))]


def quoted(path) -> str:
    """A file name as messages print it: ``repr``-quoted, so that control characters in it
    (an escape sequence, a newline) reach neither the terminal nor a log as themselves."""
    return repr(str(path))


def input_stamp(paths) -> str:
    """A short digest of the (path, size, modification time) of ``paths``: a rerun that
    finds another stamp knows an input was replaced, edited, added or removed."""
    digest = hashlib.sha256()
    for path in paths:
        try:
            stat = os.stat(path)
            digest.update(f"{path}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode(
                "utf-8", "surrogateescape"))
        except OSError:
            digest.update(f"{path}\0missing\n".encode("utf-8", "surrogateescape"))
    return digest.hexdigest()[:16]


def _check_writable(path: Path) -> None:
    """InputError unless ``path`` can be created or replaced as a file."""
    if path.is_dir():
        raise InputError(f"{quoted(path)}: is a folder, not a file")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{quoted(path)}: {quoted(parent)} is a file, not a folder")
            break


def make_folder(folder: str | os.PathLike) -> Path:
    """Create ``folder`` (and its parents) if needed; one that cannot be created raises
    InputError naming it and why."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{quoted(folder)}: cannot be created ({exc.strerror})") from None
    return folder


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` only on success.

    A crash or exception leaves no half-written output behind. The file gets the
    permissions ``open`` would give it (mkstemp's are owner-only). A target that is a folder,
    or whose parent is a file or cannot be written, raises InputError before anything is
    written.
    """
    path = Path(path)
    _check_writable(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f"{TMP_PREFIX}{path.name}.", suffix=TMP_SUFFIX,
                                   dir=path.parent)
    except OSError as exc:
        raise InputError(f"{quoted(path)}: cannot be written ({exc.strerror})") from None
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def temporary_path(path: str | os.PathLike) -> Path:
    """A temporary name beside ``path`` for a write renamed onto it at the end (this
    process's; :func:`remove_stale_temporaries` knows it by its prefix)."""
    path = Path(path)
    return path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}{TMP_SUFFIX}")


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that killed writes of this package left in ``folder``
    (``.kalicalib-<name>.<random>.tmp``; a user's own ``.*.tmp`` files are left alone);
    returns what was deleted."""
    removed = []
    for tmp in Path(folder).glob(f"{TMP_PREFIX}*{TMP_SUFFIX}"):
        with contextlib.suppress(OSError):
            tmp.unlink()
            removed.append(tmp)
    return removed


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path, "wb") as handle:
        handle.write(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_output(path) as handle:
        handle.write(text)


def file_sha256(path: str | os.PathLike, what: str = "file") -> str:
    """The SHA-256 hex digest of a file, read in 1 MiB blocks; an unreadable file raises
    InputError naming ``what``."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError as exc:
        raise InputError(f"{quoted(path)}: {what} not found or unreadable ({exc.strerror})"
                         ) from None
    return digest.hexdigest()


def load_json(path: str | os.PathLike, what: str = "file"):
    """Parse a JSON file; a missing, unreadable or invalid file raises InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{quoted(path)}: {what} not found")
    try:
        with open(path) as handle:
            return json.load(handle)
    except json.JSONDecodeError as exc:
        raise InputError(f"{quoted(path)}: not valid JSON ({exc.msg} at line {exc.lineno})"
                         ) from None
    except (OSError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"{quoted(path)}: cannot be read ({one_line(exc)})") from None


def write_json(path: str | os.PathLike, data, indent: int | None = None) -> None:
    """Write JSON atomically (temporary file + rename); ``indent`` as ``json.dump``'s, and
    then a final newline."""
    with atomic_output(path) as handle:
        json.dump(data, handle, indent=indent)
        if indent is not None:
            handle.write("\n")


def check_image_size(path: str | os.PathLike, max_pixels: int = MAX_IMAGE_PIXELS) -> None:
    """InputError when the header of the image at ``path`` claims more than ``max_pixels``
    pixels; read from the header (Pillow), nothing decoded. A header Pillow cannot read is
    left to the decoder."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            with Image.open(path) as image:
                width, height = image.size
        except Image.DecompressionBombError:  # over Pillow's own limit, far over ours
            raise InputError(f"{quoted(path)}: the image's header claims over "
                             f"{2 * Image.MAX_IMAGE_PIXELS / 1e6:.0f} million pixels (the "
                             f"limit is {max_pixels / 1e6:g} million)") from None
        except (OSError, ValueError, SyntaxError):
            return
    if width * height > max_pixels:
        raise InputError(f"{quoted(path)}: {width}x{height} px is over the limit of "
                         f"{max_pixels / 1e6:g} million pixels")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) BGR uint8; missing, corrupt or too large files (over
    :data:`MAX_IMAGE_PIXELS`, checked from the header) raise InputError."""
    path = Path(path)
    if not path.is_file():
        if path.is_dir():
            raise InputError(f"{quoted(path)}: is a folder, not an image")
        broken = path.is_symlink()
        raise InputError(f"{quoted(path)}: {'broken link' if broken else 'image not found'}")
    check_image_size(path)
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"{quoted(path)}: cannot be read ({exc.strerror})") from None
    try:
        image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    except cv2.error as exc:
        raise InputError(f"{quoted(path)}: not a readable image ({one_line(exc)})") from None
    if image is None:
        raise InputError(f"{quoted(path)}: not a readable image")
    return image


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Encode by the suffix of ``path`` and write atomically."""
    path = Path(path)
    suffix = path.suffix.lower() or ".png"
    if suffix not in IMAGE_SUFFIXES:
        raise InputError(f"{quoted(path)}: unknown image type {suffix!r} (use one of "
                         f"{', '.join(IMAGE_SUFFIXES)})")
    try:
        ok, buffer = cv2.imencode(suffix, image)
    except cv2.error:
        ok = False
    if not ok:
        raise InputError(f"{quoted(path)}: cannot encode an image as {suffix}")
    atomic_write_bytes(path, buffer.tobytes())


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "kalicalib") -> Iterator[Path]:
    """Hold ``folder/.kalicalib.lock`` (it names the owner's pid) while the block runs.

    A lock held by a live process raises InputError naming the folder and the pid; a lock
    left by a dead process is taken over. Two jobs writing the same output folder would
    otherwise silently drop each other's entries.
    """
    folder = Path(folder)
    _check_writable(folder / LOCK_NAME)
    make_folder(folder)
    lock = folder / LOCK_NAME
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = _lock_owner(lock)
            if owner is not None and _alive(owner):
                raise InputError(f"{quoted(folder)}: in use by another {what} process (pid "
                                 f"{owner}; remove {quoted(lock)} if that is wrong)") from None
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()  # stale: its owner is gone
            continue
        except OSError as exc:
            raise InputError(f"{quoted(folder)}: cannot be written ({exc.strerror})") from None
        with os.fdopen(fd, "w") as handle:
            handle.write(f"{os.getpid()}\n")
        break
    else:
        raise InputError(f"{quoted(folder)}: cannot take the lock {quoted(lock)}")
    try:
        yield lock
    finally:
        if _lock_owner(lock) == os.getpid():
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()


def _lock_owner(lock: Path) -> int | None:
    try:
        return int(lock.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True
