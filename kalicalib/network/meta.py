"""What a weights file says about itself, and where the bundled model lives (no torch).

A checkpoint, a release file and an exported ONNX model all carry the same meta mapping:
``net`` (:class:`NetConfig` fields), ``grid`` (:meth:`KeypointGrid.as_dict`), ``input_size``
[W, H], ``normalize`` (``"imagenet"`` or ``"none"``) and optionally ``mean_camera`` (a
challenge-format camera: the fallback), ``courts`` (the courts it was trained on; the
grid's court when absent) and ``rescue`` (an adapted model's starting weights, ``"bundled"``
or a path: they register the images these weights fall back on). :class:`ModelMeta` is its
one parser.
"""

from __future__ import annotations

import stat
from dataclasses import dataclass
from pathlib import Path

from ..camera import Camera
from ..challenge import camera_from_entry
from ..court import KeypointGrid
from ..errors import InputError
from .config import NetConfig

CHECKPOINT_FORMAT = "kalicalib-checkpoint-1"
RELEASE_FORMAT = "kalicalib-release-1"
ONNX_META_KEY = "kalicalib_meta"  # metadata_props key of an exported ONNX model
NORMALIZATIONS = ("imagenet", "none")
MIN_INPUT_PX, MAX_INPUT_PX = 16, 8192  # a network input side, px
MAX_WEIGHTS_BYTES = 2 << 30  # ONNX's protobuf limit; the bundled model is 29 MB
BUNDLED_WEIGHTS = Path(__file__).resolve().parents[1] / "assets" / "model.pt"


def bundled_weights_path() -> Path:
    """The release model shipped in the package, ``kalicalib/assets/model.pt``."""
    if not BUNDLED_WEIGHTS.is_file():
        raise InputError(f"no weights given and no bundled model at {BUNDLED_WEIGHTS}: pass "
                         "--weights (a checkpoint .pt or an exported .onnx)")
    return BUNDLED_WEIGHTS


def weights_path(weights) -> Path:
    """``weights`` as a path; None or ``"bundled"`` is the bundled model.

    A path that exists must be a regular file (not a device, a FIFO or a folder) of at most
    :data:`MAX_WEIGHTS_BYTES`, checked from its metadata alone before anything reads it
    (else InputError); a missing path is returned for the caller to report.
    """
    if weights in (None, "bundled"):
        return bundled_weights_path()
    path = Path(weights)
    check_weights_file(path)
    return path


def check_weights_file(path: Path) -> None:
    """InputError unless ``path`` is missing or a regular file of plausible size."""
    try:
        info = path.stat()
    except OSError:
        return
    where = repr(str(path))
    if stat.S_ISDIR(info.st_mode):
        raise InputError(f"{where}: weights must be a file, not a folder")
    if not stat.S_ISREG(info.st_mode):
        kind = ("a FIFO" if stat.S_ISFIFO(info.st_mode) else "a device"
                if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode) else "a socket"
                if stat.S_ISSOCK(info.st_mode) else "not a regular file")
        raise InputError(f"{where}: weights must be a regular file, this is {kind}")
    if info.st_size > MAX_WEIGHTS_BYTES:
        raise InputError(f"{where}: {info.st_size / 2**30:.1f} GiB is not a plausible weights "
                         f"file (at most {MAX_WEIGHTS_BYTES >> 30} GiB)")


def weights_reference(path) -> str:
    """How a weights file names another one: ``"bundled"`` for the bundled model (wherever
    the package is installed), else the absolute path."""
    path = Path(path).resolve()
    return "bundled" if path == BUNDLED_WEIGHTS.resolve() else str(path)


@dataclass(frozen=True)
class ModelMeta:
    """The typed meta of a weights file; ``raw`` is the mapping as stored."""

    net: NetConfig
    grid: KeypointGrid
    input_size: tuple[int, int]
    normalize: str = "imagenet"
    mean_camera: Camera | None = None
    raw: dict | None = None
    courts: tuple[str, ...] = ("fiba",)

    @classmethod
    def from_dict(cls, meta: dict, where: str = "checkpoint") -> "ModelMeta":
        if not isinstance(meta, dict):
            raise InputError(f"{where}: meta must be a mapping, got {type(meta).__name__}")
        for key in ("net", "grid", "input_size"):
            if key not in meta:
                raise InputError(f"{where}: checkpoint meta lacks {key!r}")
        net = NetConfig.from_dict({**meta["net"], "pretrained": None}, f"{where}: meta.net")
        grid = KeypointGrid.from_dict(meta["grid"], f"{where}: meta.grid")
        try:
            w, h = (int(s) for s in meta["input_size"])
        except (TypeError, ValueError):
            raise InputError(f"{where}: meta.input_size must be [W, H], got "
                             f"{meta['input_size']!r}") from None
        if not (MIN_INPUT_PX <= w <= MAX_INPUT_PX and MIN_INPUT_PX <= h <= MAX_INPUT_PX):
            raise InputError(f"{where}: meta.input_size must be [W, H] of {MIN_INPUT_PX}–"
                             f"{MAX_INPUT_PX} px each, got {meta['input_size']!r}")
        normalize = meta.get("normalize", "imagenet")
        if normalize not in NORMALIZATIONS:
            raise InputError(f"{where}: normalize must be 'imagenet' or 'none', got {normalize!r}")
        mean_camera = None
        if meta.get("mean_camera"):
            mean_camera = camera_from_entry(meta["mean_camera"], f"{where}: mean_camera")
        courts = meta.get("courts") or [grid.court.name]
        if not isinstance(courts, (list, tuple)) or not all(isinstance(c, str) for c in courts):
            raise InputError(f"{where}: courts must be a list of court names, got {courts!r}")
        return cls(net, grid, (w, h), normalize, mean_camera, dict(meta), tuple(courts))

    def check_compatible(self, net: NetConfig, grid: KeypointGrid, where: str) -> None:
        """Raise unless these weights are of ``net`` and ``grid`` (fine-tuning needs both)."""
        theirs = {**self.net.as_dict(), "pretrained": None}
        ours = {**net.as_dict(), "pretrained": None}
        if theirs != ours:
            changed = sorted(k for k in ours if ours[k] != theirs.get(k))
            raise InputError(f"{where}: its network differs from the config's in {changed} "
                             f"({[theirs.get(k) for k in changed]} vs "
                             f"{[ours[k] for k in changed]})")
        if self.grid.as_dict() != grid.as_dict():
            raise InputError(f"{where}: its keypoint grid {self.grid.as_dict()} is not the "
                             f"config's {grid.as_dict()}")
