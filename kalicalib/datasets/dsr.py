"""The DeepSportRadar "basketball-instants-dataset" (Kaggle layout) and its official split.

On disk::

    <root>/basketball-instants-dataset.json            list of instants
    <root>/<arena_label>/<game_id>/camcourt<c+1>_<timestamp>_<offset>.png   raw image
    <root>/<arena_label>/<game_id>/camcourt<c+1>_<timestamp>.json           calibration

A calibration JSON holds ``"calibration": {KK (9, row-major), R (9), T (3), kc (5), poscam,
img_width, img_height}`` in cm; the raw images are distorted (kc ≠ 0) and the camera built
here keeps that distortion. The official split is by arena (fold A test, B val, C–E train);
``split="all"`` takes every arena (the challenge model was trained so).
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError
from tqdm import tqdm

from ..camera import Camera
from ..challenge import flat_numbers
from ..errors import InputError, KalicalibError
from ..files import load_json, quoted, read_image
from .base import Frame

INSTANTS_FILE = "basketball-instants-dataset.json"

FOLDS: dict[str, tuple[str, ...]] = {
    "A": ("KS-FR-CAEN", "KS-FR-LIMOGES", "KS-FR-ROANNE"),
    "B": ("KS-FR-NANTES", "KS-FR-BLOIS", "KS-FR-FOS"),
    "C": ("KS-FR-LEMANS", "KS-FR-MONACO", "KS-FR-STRASBOURG"),
    "D": ("KS-FR-GRAVELINES", "KS-FR-STCHAMOND", "KS-FR-POITIERS"),
    "E": ("KS-FR-NANCY", "KS-FR-BOURGEB", "KS-FR-VICHY"),
}
SPLIT_FOLDS: dict[str, str] = {"test": "A", "val": "B", "train": "CDE", "trainval": "BCDE",
                               "all": "ABCDE"}


def arena_fold(arena_label: str) -> str | None:
    """The fold letter of an arena, or None for an arena outside the 15 public ones."""
    for fold, arenas in FOLDS.items():
        if arena_label in arenas:
            return fold
    return None


def arena_in_split(arena_label: str, split: str) -> bool:
    """Whether an arena belongs to ``split``; unknown arenas belong to ``"all"`` only."""
    if split not in SPLIT_FOLDS:
        raise InputError(f"split: expected one of {sorted(SPLIT_FOLDS)}, got {split!r}")
    fold = arena_fold(arena_label)
    return split == "all" or (fold is not None and fold in SPLIT_FOLDS[split])


@dataclass(frozen=True)
class ViewRecord:
    """One camera of one instant: where its image and calibration live."""

    arena: str
    game_id: str
    timestamp: int
    camera_index: int  # 0-based; files say camcourt<camera_index + 1>
    offset: int
    image_path: Path
    calibration_path: Path

    @property
    def key(self) -> str:
        return f"{self.arena}/{self.game_id}/camcourt{self.camera_index + 1}_{self.timestamp}"


def read_instants(root: str | os.PathLike) -> list:
    """The raw list of instants of ``<root>/basketball-instants-dataset.json``."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{quoted(root)}: dataset folder not found")
    path = root / INSTANTS_FILE
    data = load_json(path)
    if not isinstance(data, list):
        raise InputError(f"{quoted(path)}: expected a JSON list of instants, got "
                         f"{type(data).__name__}")
    return data


def _instant_views(root: Path, entry, where: str, offset: int | None) -> list[ViewRecord]:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected an object, got {type(entry).__name__}")
    try:
        arena, game, timestamp = str(entry["arena_label"]), str(entry["game_id"]), int(
            entry["timestamp"])
    except KeyError as exc:
        raise InputError(f"{where}: missing key {exc.args[0]!r}") from None
    except (TypeError, ValueError):
        raise InputError(f"{where}: 'timestamp' is not an integer") from None
    try:
        n_cameras = int(entry.get("num_cameras", 2))
        offsets = [int(o) for o in entry.get("offsets", [0])] or [0]
    except (TypeError, ValueError):
        raise InputError(f"{where}: 'num_cameras'/'offsets' are not integers") from None
    if offset is not None and offset not in offsets:
        raise InputError(f"{where}: offset {offset} not among the instant's offsets {offsets}")
    chosen = offsets[0] if offset is None else offset
    folder = root / arena / game
    if not folder.resolve().is_relative_to(root.resolve()) or Path(arena).is_absolute():
        raise InputError(f"{where}: arena_label/game_id {arena!r}/{game!r} leave the dataset "
                         f"folder {root}")
    return [ViewRecord(arena, game, timestamp, c, chosen,
                       folder / f"camcourt{c + 1}_{timestamp}_{chosen}.png",
                       folder / f"camcourt{c + 1}_{timestamp}.json")
            for c in range(n_cameras)]


def list_views(root: str | os.PathLike, split: str = "all", offset: int | None = None,
               problems: list[str] | None = None) -> list[ViewRecord]:
    """Views of the instants in ``split``, in file order.

    ``offset`` picks which image of an instant (default: its first offset, normally 0).
    Malformed instants raise :class:`InputError`, or are recorded in ``problems`` and
    skipped when that list is given.
    """
    root = Path(root)
    arena_in_split("", split)  # validates the split name
    views: list[ViewRecord] = []
    for i, entry in enumerate(read_instants(root)):
        try:
            records = _instant_views(root, entry, f"{root / INSTANTS_FILE}[{i}]", offset)
        except InputError as exc:
            if problems is None:
                raise
            problems.append(str(exc))
            continue
        views.extend(r for r in records if arena_in_split(r.arena, split))
    return views


def read_calibration(path: str | os.PathLike) -> Camera:
    """The raw (distorted) camera of a ``camcourt*_<timestamp>.json`` calibration file."""
    path = Path(path)
    data = load_json(path)
    calib = data.get("calibration") if isinstance(data, dict) else None
    if not isinstance(calib, dict):
        raise InputError(f"{quoted(path)}: expected an object with a 'calibration' object")
    where = f"{quoted(path)}: calibration"
    K = flat_numbers(calib, "KK", 9, where).reshape(3, 3)
    R = flat_numbers(calib, "R", 9, where).reshape(3, 3)
    T = flat_numbers(calib, "T", 3, where)
    kc = flat_numbers(calib, "kc", 5, where) if "kc" in calib else np.zeros(5)
    size = None
    if "img_width" in calib and "img_height" in calib:
        size = tuple(int(flat_numbers(calib, k, 1, where)[0]) for k in ("img_width", "img_height"))
    try:
        return Camera(K=K, R=R, T=T, kc=kc, image_size=size)
    except KalicalibError as exc:
        raise type(exc)(f"{path}: {exc}") from None


class DeepSportDataset:
    """The raw frames (distorted image + its calibrated camera) of one split.

    A :class:`~kalicalib.datasets.base.FrameSource`; the frames do not change with the
    epoch. Files are read lazily: a missing or corrupt image or calibration raises
    :class:`InputError` naming the file when that frame is read.

    Args:
        root: the dataset folder holding ``basketball-instants-dataset.json``.
        split: "train" (folds C–E), "val" (B), "test" (A), "trainval" or "all".
        offset: which image of each instant; default its first offset (normally 0).
    """

    def __init__(self, root: str | os.PathLike, split: str = "train", offset: int | None = None):
        self.root = Path(root)
        self.split = split
        self.views = list_views(self.root, split, offset)

    def __len__(self) -> int:
        return len(self.views)

    def camera(self, index: int) -> Camera:
        """The raw camera of view ``index`` without reading the image."""
        return read_calibration(self.views[index].calibration_path)

    def __getitem__(self, index: int) -> Frame:
        view = self.views[index]
        camera = read_calibration(view.calibration_path)
        image = read_image(view.image_path)
        size = (image.shape[1], image.shape[0])
        if camera.image_size is None:
            camera = Camera(camera.K, camera.R, camera.T, camera.kc, image_size=size)
        elif camera.image_size != size:
            raise InputError(f"{quoted(view.image_path)}: image is {size[0]}x{size[1]} but its "
                             f"calibration says {camera.image_size[0]}x{camera.image_size[1]}")
        return Frame(image=image, camera=camera, key=view.key)

    def set_epoch(self, epoch: int) -> None:
        """Raw frames are the same every epoch."""


@dataclass
class DatasetReport:
    """What :func:`scan` found: counts per arena and split, image sizes, problems."""

    root: Path
    instants: int = 0
    views_per_arena: Counter = field(default_factory=Counter)
    instants_per_arena: Counter = field(default_factory=Counter)
    image_sizes: Counter = field(default_factory=Counter)
    problems: list[str] = field(default_factory=list)

    def views_per_split(self) -> dict[str, int]:
        return {split: sum(n for arena, n in self.views_per_arena.items()
                           if arena_in_split(arena, split))
                for split in ("train", "val", "test", "all")}

    def as_dict(self) -> dict:
        return {
            "root": str(self.root), "instants": self.instants,
            "arenas": {a: {"fold": arena_fold(a), "instants": self.instants_per_arena[a],
                           "views": n} for a, n in sorted(self.views_per_arena.items())},
            "views_per_split": self.views_per_split(),
            "image_sizes": {f"{w}x{h}": n for (w, h), n in sorted(self.image_sizes.items())},
            "problems": list(self.problems),
        }


def _image_size_from_header(path: Path) -> tuple[int, int]:
    """(width, height) from the file header (no full decode); InputError when unreadable."""
    if not path.is_file():
        raise InputError(f"{quoted(path)}: image not found")
    try:
        with Image.open(path) as image:
            return image.size
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{quoted(path)}: not a readable image ({exc})") from None


def scan(root: str | os.PathLike, decode: bool = False, progress: bool = True) -> DatasetReport:
    """Check every view of the dataset at ``root``; per-item problems are collected.

    Reads every calibration and every image header (``decode=True``: the full image).
    Raises :class:`InputError` only when the instants file itself is missing or unreadable.
    """
    root = Path(root)
    report = DatasetReport(root=root)
    report.instants = len(read_instants(root))
    views = list_views(root, "all", problems=report.problems)
    seen_instants = set()
    for view in tqdm(views, desc="scanning views", unit="view", disable=not progress):
        if arena_fold(view.arena) is None and view.arena not in report.views_per_arena:
            report.problems.append(f"{view.arena}: arena not in the official folds "
                                   "(used by split='all' only)")
        report.views_per_arena[view.arena] += 1
        if (view.arena, view.game_id, view.timestamp) not in seen_instants:
            seen_instants.add((view.arena, view.game_id, view.timestamp))
            report.instants_per_arena[view.arena] += 1
        try:
            camera = read_calibration(view.calibration_path)
            if decode:
                image = read_image(view.image_path)
                size = (image.shape[1], image.shape[0])
            else:
                size = _image_size_from_header(view.image_path)
            report.image_sizes[size] += 1
            if camera.image_size is not None and camera.image_size != size:
                report.problems.append(
                    f"{view.image_path}: image is {size[0]}x{size[1]} but its calibration "
                    f"says {camera.image_size[0]}x{camera.image_size[1]}")
        except KalicalibError as exc:
            report.problems.append(str(exc))
    return report


def format_report(report: DatasetReport) -> str:
    """The human-readable summary printed by ``kalicalib dataset info``."""
    lines = [f"dataset        {report.root}", f"instants       {report.instants}",
             f"arenas         {len(report.views_per_arena)}"]
    for arena, n in sorted(report.views_per_arena.items()):
        fold = arena_fold(arena) or "-"
        lines.append(f"  {arena:<22} fold {fold}  {report.instants_per_arena[arena]:>4} "
                     f"instants  {n:>4} views")
    split_text = "  ".join(f"{s} {n}" for s, n in report.views_per_split().items())
    lines.append(f"views          {split_text}")
    sizes = ", ".join(f"{w}x{h} ({n})" for (w, h), n in sorted(report.image_sizes.items()))
    lines.append(f"image sizes    {sizes or '-'}")
    lines.append(f"problems       {len(report.problems)}")
    lines.extend(f"  {p}" for p in report.problems)
    return "\n".join(lines)
