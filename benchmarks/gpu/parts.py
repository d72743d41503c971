"""Files split into parts small enough to come back from the device machine, and joined.

The device tool returns at most 8 files of at most 16 MiB each, so a 28 MiB release file
travels as ``NAME.part00``, ``NAME.part01``, … of at most ``max_part_bytes`` each; the
manifest entry of :func:`split_file` records each part's size and SHA-256 and the whole
file's, and :func:`join_parts` checks all of them before it writes the file (atomically).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from kalicalib.errors import InputError
from kalicalib.files import atomic_output

MIB = 2 ** 20


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def split_file(path: Path, out_dir: Path, max_part_bytes: int = 15 * MIB) -> dict:
    """Write ``out_dir/<name>.partNN`` (each ≤ ``max_part_bytes``) of ``path``.

    Returns the manifest entry: ``{"name", "size", "sha256", "parts": [{"file", "size",
    "sha256"}, …]}``.
    """
    if max_part_bytes < 1:
        raise InputError(f"max_part_bytes: must be ≥ 1, got {max_part_bytes}")
    data = Path(path).read_bytes()
    parts = []
    for k, start in enumerate(range(0, max(len(data), 1), max_part_bytes)):
        chunk = data[start:start + max_part_bytes]
        name = f"{Path(path).name}.part{k:02d}"
        with atomic_output(Path(out_dir) / name, "wb") as handle:
            handle.write(chunk)
        parts.append({"file": name, "size": len(chunk), "sha256": sha256_bytes(chunk)})
    return {"name": Path(path).name, "size": len(data), "sha256": sha256_bytes(data),
            "parts": parts}


def join_parts(folder: Path, entry: dict, dest: Path) -> Path:
    """Reassemble one manifest entry's parts from ``folder`` into ``dest``, every size and
    SHA-256 checked first (a one-line InputError names the first that differs)."""
    folder, chunks = Path(folder), []
    for part in entry["parts"]:
        path = folder / part["file"]
        if not path.is_file():
            raise InputError(f"{str(path)!r}: part missing")
        chunk = path.read_bytes()
        if len(chunk) != part["size"] or sha256_bytes(chunk) != part["sha256"]:
            raise InputError(f"{str(path)!r}: {len(chunk)} bytes, SHA-256 "
                             f"{sha256_bytes(chunk)[:12]}…; the manifest says {part['size']} "
                             f"bytes, {part['sha256'][:12]}…")
        chunks.append(chunk)
    data = b"".join(chunks)
    if len(data) != entry["size"] or sha256_bytes(data) != entry["sha256"]:
        raise InputError(f"{entry['name']!r}: the joined parts have SHA-256 "
                         f"{sha256_bytes(data)[:12]}…, the manifest says {entry['sha256'][:12]}…")
    with atomic_output(dest, "wb") as handle:
        handle.write(data)
    return Path(dest)
