"""The items of a batch: what the command line and manifests name, checked before any work.

An INPUT is a video file, a folder of images, a glob of those, or a manifest (``.csv``
with a header row, or ``.jsonl``: one object per line) whose columns are :data:`COLUMNS`.
A folder is one item: by default a set of stills registered by ``kalicalib predict``
(``kind`` ``stills``), with ``--folders video`` (or ``kind: video`` in a manifest) the
consecutive frames of one video, registered by ``kalicalib video``. Relative paths in a
manifest are relative to the manifest's folder. Every problem found here (an unknown
column, a missing file, a bad number, an image file given alone, the same item twice) is
one :class:`~kalicalib.errors.InputError` naming the input, raised before anything runs.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..court import COURTS
from ..errors import InputError
from ..files import IMAGE_SUFFIXES, natural_key

KINDS = ("video", "stills")
COLUMNS = ("path", "name", "kind", "court", "weights", "start", "end", "points")
MANIFEST_SUFFIXES = (".csv", ".jsonl")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=-]*")  # an item's output folder


@dataclass(frozen=True)
class BatchItem:
    """One video or folder of the batch, written to ``DIR/<name>/``.

    ``kind``: ``video`` (a video file or a folder of frames, run as ``kalicalib video``) or
    ``stills`` (a folder of images, run as ``kalicalib predict``). ``start_s``/``end_s``:
    the part of a video registered, in seconds; ``points``: a ``--points`` file.
    """

    name: str
    path: str
    kind: str
    court: str = "fiba"
    weights: str | None = None
    start_s: float | None = None
    end_s: float | None = None
    points: str | None = None

    def identity(self, weights_id: str, options: dict) -> dict:
        """What a finished item's stamp records: a rerun skips the item when it matches
        (the input by size and modification time, the weights by content)."""
        return {"kind": self.kind, "input": str(Path(self.path).resolve()),
                "input_stamp": input_stamp(Path(self.path)), "court": self.court,
                "weights": weights_id, "start_s": self.start_s, "end_s": self.end_s,
                "points": self.points and str(Path(self.points).resolve()),
                "points_stamp": self.points and input_stamp(Path(self.points)),
                "options": options}


def input_stamp(path: Path) -> list | str | None:
    """A file's ``[size, mtime_ns]``; a folder's digest of its entries' names, sizes and
    modification times (an added, removed or edited image changes it)."""
    try:
        if not path.is_dir():
            stat = path.stat()
            return [stat.st_size, stat.st_mtime_ns]
        digest = hashlib.sha256()
        for entry in sorted(path.iterdir()):
            stat = entry.stat()
            digest.update(f"{entry.name}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode())
        return digest.hexdigest()[:16]
    except OSError:
        return None


def collect_items(inputs: list[str], court: str = "fiba", weights: str | None = None,
                  folders: str = "stills") -> list[BatchItem]:
    """The items of ``inputs`` in order, with the command line's ``court``, ``weights`` and
    kind of folders as defaults (a manifest's cells override them)."""
    if folders not in KINDS:
        raise InputError(f"--folders: must be one of {KINDS}, got {folders!r}")
    if weights is not None:
        _check_file(weights, "--weights")
    rows: list[tuple[dict, str]] = []  # (fields, where) before names are given
    for text in inputs:
        path = Path(text)
        if path.suffix.lower() in MANIFEST_SUFFIXES and path.is_file():
            rows += _read_manifest(path)
        elif not path.exists() and glob.has_magic(text):
            found = sorted(glob.glob(text, recursive=True), key=natural_key)
            if not found:
                raise InputError(f"{text!r}: the pattern matches no files")
            rows += [({"path": p}, f"{text!r}") for p in found]
        else:
            rows.append(({"path": text}, "the command line"))
    if not rows:
        raise InputError("batch: no inputs given")
    items = [_item(fields, where, court, weights, folders) for fields, where in rows]
    return _named(items)


def _read_manifest(path: Path) -> list[tuple[dict, str]]:
    """(fields, where) of each row; cells are text (CSV) or JSON values (JSONL)."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{str(path)!r}: manifest cannot be read ({exc})") from None
    rows = []
    if path.suffix.lower() == ".csv":
        reader = csv.reader(text.splitlines())
        header = [h.strip() for h in next(reader, [])]
        _check_columns(header, f"{str(path)!r} header")
        if "path" not in header:
            raise InputError(f"{str(path)!r}: the manifest needs a 'path' column "
                             f"(columns: {', '.join(COLUMNS)})")
        for number, cells in enumerate(reader, start=2):
            if not any(c.strip() for c in cells):
                continue
            if len(cells) != len(header):
                raise InputError(f"{str(path)!r} line {number}: {len(cells)} cells, the header "
                                 f"has {len(header)}")
            rows.append(({k: c.strip() for k, c in zip(header, cells) if c.strip()},
                         f"{str(path)!r} line {number}"))
    else:
        for number, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            where = f"{str(path)!r} line {number}"
            try:
                fields = json.loads(line)
            except ValueError as exc:
                raise InputError(f"{where}: not valid JSON ({exc})") from None
            if not isinstance(fields, dict):
                raise InputError(f"{where}: expected an object with a \"path\"")
            _check_columns(list(fields), where)
            rows.append(({k: v for k, v in fields.items() if v is not None}, where))
    if not rows:
        raise InputError(f"{str(path)!r}: the manifest lists no items")
    base = path.parent
    for fields, _ in rows:  # relative to the manifest
        for key in ("path", "weights", "points"):
            if isinstance(fields.get(key), str) and not Path(fields[key]).is_absolute():
                fields[key] = str(base / fields[key])
    return rows


def _check_columns(columns: list[str], where: str) -> None:
    unknown = [c for c in columns if c not in COLUMNS]
    if unknown:
        raise InputError(f"{where}: unknown column {unknown[0]!r} (known: {', '.join(COLUMNS)})")


def _item(fields: dict, where: str, court: str, weights: str | None, folders: str
          ) -> BatchItem:
    text = _text(fields, "path", where)
    if text is None:
        raise InputError(f"{where}: no path")
    path = Path(text)
    if not path.exists():
        raise InputError(f"{text!r} ({where}): no such file or folder")
    if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError(f"{text!r} ({where}): an image; give its folder (a folder of "
                         "images is one item)")
    kind = _text(fields, "kind", where) or (folders if path.is_dir() else "video")
    if kind not in KINDS:
        raise InputError(f"{where}: kind must be one of {KINDS}, got {kind!r}")
    if kind == "stills" and not path.is_dir():
        raise InputError(f"{text!r} ({where}): kind stills needs a folder of images")
    court = _text(fields, "court", where) or court
    if court not in COURTS:
        raise InputError(f"{where}: unknown court {court!r} (known: {', '.join(sorted(COURTS))})")
    item_weights = _text(fields, "weights", where)
    if item_weights is not None:
        _check_file(item_weights, where)
    points = _text(fields, "points", where)
    if points is not None:
        _check_file(points, where)
    start, end = _seconds(fields, "start", where), _seconds(fields, "end", where)
    if start is not None and end is not None and end <= start:
        raise InputError(f"{where}: end {end} must be after start {start}")
    if kind == "stills" and (start is not None or end is not None or points is not None):
        raise InputError(f"{text!r} ({where}): start, end and points are for videos, not "
                         "stills")
    return BatchItem(_text(fields, "name", where) or "", text, kind, court,
                     item_weights or weights, start, end, points)


def _text(fields: dict, key: str, where: str) -> str | None:
    value = fields.get(key)
    if value is None or isinstance(value, str):
        return value or None
    raise InputError(f"{where}: {key} must be text, got {value!r}")


def _seconds(fields: dict, key: str, where: str) -> float | None:
    value = fields.get(key)
    if value is None:
        return None
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {key} must be a number of seconds, got {value!r}") from None
    if not math.isfinite(seconds) or seconds < 0:
        raise InputError(f"{where}: {key} must be a finite number of seconds ≥ 0, "
                         f"got {value!r}")
    return seconds


def _check_file(text: str, where: str) -> None:
    if not Path(text).is_file():
        raise InputError(f"{text!r} ({where}): no such file")


def _named(items: list[BatchItem]) -> list[BatchItem]:
    """Give every item its output folder: the manifest's ``name``, else the file's stem
    (a folder's name); names several items share get their parent folder's name in front
    (``seq_000-sequence``), then ``-2``, ``-3`` … in input order."""
    seen = {}
    for item in items:
        key = (str(Path(item.path).resolve()), item.kind, item.court, item.start_s, item.end_s)
        if key in seen:
            raise InputError(f"{item.path!r}: given twice (also as {seen[key]!r}) with the "
                             "same court and times")
        seen[key] = item.path
    for item in items:
        if item.name and not _NAME.fullmatch(item.name):
            raise InputError(f"name {item.name!r}: an item's folder name is letters, digits "
                             "and _ . + = -, not starting with . or -")
    given = [item.name for item in items if item.name]
    if len(set(given)) != len(given):
        twice = next(n for n in given if given.count(n) > 1)
        raise InputError(f"name {twice!r}: given to more than one item")

    def base(item: BatchItem) -> str:
        path = Path(item.path)
        return _safe(path.name if path.is_dir() else path.stem)

    bases = [base(item) for item in items if not item.name]
    taken = set(given)
    out = []
    for item in items:
        if item.name:
            out.append(item)
            continue
        name = base(item)
        if bases.count(name) > 1:
            name = f"{_safe(Path(item.path).resolve().parent.name)}-{name}"
        candidate, k = name, 1
        while candidate in taken:
            k += 1
            candidate = f"{name}-{k}"
        taken.add(candidate)
        out.append(BatchItem(candidate, item.path, item.kind, item.court, item.weights,
                             item.start_s, item.end_s, item.points))
    return out


def _safe(text: str) -> str:
    """A folder name from a file name: unusual characters become ``_``."""
    text = re.sub(r"[^A-Za-z0-9_.+=-]", "_", text).lstrip(".-")
    return text or "item"
