"""The cache of exported networks: each model file beside an entry that records its digest.

A cache entry is ``NAME.onnx`` (the model) and ``NAME.json``: the format, the SHA-256 of the
weights file it was made from, the SHA-256 and size of the model file itself, and what made
it (an int8 entry also holds its check, :mod:`.quantize`). A model is used only when its
bytes match the entry, and it is run from exactly the bytes that were checked; a damaged,
truncated, replaced or unrecorded file is made again. An entry may also record a refusal (an
int8 model that failed its check): then no model file is kept and the reason is reused.

When the cache folder cannot be written, entries go to a private folder in the system's
temporary directory (``kalicalib-cache-<uid>``, owner-only), and when that cannot be
written either, the models are kept in memory for the run; either way the user is told once.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..files import atomic_write_bytes, write_json

CACHE_ENV = "KALICALIB_CACHE"
ENTRY_FORMAT = "kalicalib-onnx-cache-2"
_SAID: set[str] = set()  # messages already printed by this process


def say_once(message: str) -> None:
    """Print ``kalicalib: message`` to stderr unless this process already did."""
    if message not in _SAID:
        _SAID.add(message)
        print(f"kalicalib: {message}", file=sys.stderr)


def cache_dir() -> Path:
    """Where exported networks are kept: ``$KALICALIB_CACHE``, else
    ``$XDG_CACHE_HOME/kalicalib``, else ``~/.cache/kalicalib``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "kalicalib"


def _can_write(folder: Path) -> str | None:
    """None when files can be created in ``folder`` (made if missing), else why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".kalicalib-probe-"):
            pass
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


def _temp_folder() -> Path:
    return Path(tempfile.gettempdir()) / f"kalicalib-cache-{os.getuid()}"


def _owned(folder: Path) -> bool:
    """Whether ``folder`` is a real folder of this user that nobody else can write."""
    try:
        info = folder.lstat()
    except OSError:
        return False
    return (stat.S_ISDIR(info.st_mode) and info.st_uid == os.getuid()
            and not info.st_mode & 0o022)


def _private_temp_dir() -> Path | None:
    """``$TMPDIR/kalicalib-cache-<uid>``, owner-only; None when it cannot be used safely."""
    folder = _temp_folder()
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
    except OSError:
        return None
    return folder if _owned(folder) and _can_write(folder) is None else None


def writable_cache() -> Path | None:
    """The folder entries are written to (see the module docstring); None: memory only."""
    folder = cache_dir()
    why = _can_write(folder)
    if why is None:
        return folder
    fallback = _private_temp_dir()
    if fallback is not None:
        say_once(f"the cache {str(folder)!r} cannot be written ({why}): exported networks "
                 f"are kept in {str(fallback)!r}")
    else:
        say_once(f"the cache {str(folder)!r} cannot be written ({why}): exported networks "
                 "are kept in memory for this run")
    return fallback


@dataclass
class CachedModel:
    """A model as found in or stored to the cache: its checked bytes, its entry, and the
    file it lies in (None when kept in memory)."""

    data: bytes | None
    entry: dict
    path: Path | None = None


def folders() -> list[Path]:
    """Where an entry may be found: the cache, then the private temporary folder."""
    folders = [cache_dir()]
    fallback = _temp_folder()
    if fallback not in folders and _owned(fallback):  # never another user's planted folder
        folders.append(fallback)
    return folders


def lookup(name: str, expect: dict) -> CachedModel | None:
    """The cached entry ``name`` when it holds every key of ``expect`` with that value and,
    unless it records a refusal, a model file matching its recorded SHA-256 and size;
    else None (a damaged entry is named once)."""
    for folder in folders():
        entry_path = folder / f"{name}.json"
        if not entry_path.is_file():
            continue
        try:
            entry = json.loads(entry_path.read_text())
        except (OSError, ValueError):
            say_once(f"the cache entry {str(entry_path)!r} is unreadable: made again")
            continue
        if not isinstance(entry, dict) or entry.get("format") != ENTRY_FORMAT or any(
                entry.get(k) != v for k, v in expect.items()):
            continue
        if entry.get("refused"):
            return CachedModel(None, entry)
        model_path = folder / f"{name}.onnx"
        data = _read_checked(model_path, entry)
        if data is not None:
            return CachedModel(data, entry, model_path)
    return None


def _read_checked(path: Path, entry: dict) -> bytes | None:
    """The bytes of ``path`` when they match the entry's size and SHA-256, else None."""
    try:
        if path.stat().st_size != entry.get("onnx_bytes"):
            raise ValueError("size")
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        data = None
    if data is None or hashlib.sha256(data).hexdigest() != entry.get("onnx_sha256"):
        say_once(f"the cached {str(path)!r} does not match the SHA-256 its cache entry "
                 "records (damaged or replaced): it is made again, not run")
        return None
    return data


def store(name: str, data: bytes | None, entry: dict) -> CachedModel:
    """Record ``data`` (None: a refusal) under ``name``: the model file first, then its entry;
    kept in memory when no folder can be written."""
    entry = {"format": ENTRY_FORMAT, **entry}
    if data is not None:
        entry.update(onnx_sha256=hashlib.sha256(data).hexdigest(), onnx_bytes=len(data))
    else:
        entry["refused"] = True
    folder = writable_cache()
    if folder is None:
        return CachedModel(data, entry)
    model_path = folder / f"{name}.onnx"
    try:
        if data is not None:
            atomic_write_bytes(model_path, data)
        else:
            with contextlib.suppress(FileNotFoundError):
                model_path.unlink()
        write_json(folder / f"{name}.json", entry, indent=1)
    except (InputError, OSError) as exc:
        say_once(f"the cache {str(folder)!r} cannot be written ({exc}): exported networks are "
                 "kept in memory for this run")
        return CachedModel(data, entry)
    return CachedModel(data, entry, model_path if data is not None else None)


__all__ = ["CACHE_ENV", "cache_dir", "writable_cache", "CachedModel", "lookup", "store",
           "say_once", "folders"]
