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
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from .errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
TMP_SUFFIX = ".tmp"
LOCK_NAME = ".kalicalib.lock"
_UMASK = os.umask(0o022)  # read once (reading it means setting it), then restored
os.umask(_UMASK)


def natural_key(path: str | os.PathLike) -> list:
    """Sort key that orders 2.png before 10.png."""
    return [int(part) if part.isdigit() else part.lower()
            for part in re.split(r"(\d+)", str(path))]


def _check_writable(path: Path) -> None:
    """InputError unless ``path`` can be created or replaced as a file."""
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{path}: {parent} is a file, not a folder")
            break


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
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    except OSError as exc:
        raise InputError(f"{path}: cannot be written ({exc.strerror})") from None
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that killed :func:`atomic_output` writes left in ``folder``
    (``.<name>.<random>.tmp``); returns what was deleted."""
    removed = []
    for tmp in Path(folder).glob(f".*{TMP_SUFFIX}"):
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
        raise InputError(f"{path}: {what} not found or unreadable ({exc.strerror})") from None
    return digest.hexdigest()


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


def write_json(path: str | os.PathLike, data, indent: int | None = None) -> None:
    """Write JSON atomically (temporary file + rename); ``indent`` as ``json.dump``'s, and
    then a final newline."""
    with atomic_output(path) as handle:
        json.dump(data, handle, indent=indent)
        if indent is not None:
            handle.write("\n")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) BGR uint8; missing or corrupt files raise InputError."""
    path = Path(path)
    if not path.is_file():
        if path.is_dir():
            raise InputError(f"{path}: is a folder, not an image")
        broken = path.is_symlink()
        raise InputError(f"{path}: {'broken link' if broken else 'image not found'}")
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise InputError(f"{path}: not a readable image")
    return image


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Encode by the suffix of ``path`` and write atomically."""
    path = Path(path)
    suffix = path.suffix.lower() or ".png"
    if suffix not in IMAGE_SUFFIXES:
        raise InputError(f"{path}: unknown image type {suffix!r} (use one of "
                         f"{', '.join(IMAGE_SUFFIXES)})")
    try:
        ok, buffer = cv2.imencode(suffix, image)
    except cv2.error:
        ok = False
    if not ok:
        raise InputError(f"{path}: cannot encode an image as {suffix}")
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
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = _lock_owner(lock)
            if owner is not None and _alive(owner):
                raise InputError(f"{folder}: in use by another {what} process (pid {owner}; "
                                 f"remove {lock} if that is wrong)") from None
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()  # stale: its owner is gone
            continue
        with os.fdopen(fd, "w") as handle:
            handle.write(f"{os.getpid()}\n")
        break
    else:
        raise InputError(f"{folder}: cannot take the lock {lock}")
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
