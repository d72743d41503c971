"""Training configuration: YAML files with ``base:`` inheritance → :class:`TrainConfig`.

A config file is a mapping with the sections below; any section or key may be left out
(defaults are the paper's recipe, §4.2). ``base: other.yaml`` (relative to the file) is
read first and this file's keys are merged over it, section by section, so an ablation
config holds only what it changes.

```yaml
seed: 0
init: null                      # whole-network weights to start from (fine-tuning), see below
input_size: [960, 540]          # (width, height) px of the network input
net: {...}                      # kalicalib.model.NetConfig
grid: {sampling: perspective, with_rims: true}   # kalicalib.court.KeypointGrid
augment: {flip: true, color_jitter: true}        # kalicalib.datasets.augment.AugmentConfig
targets: {radius_hm: 2.5}                        # kalicalib.targets.TargetConfig
loss: {keypoint_weight: 1000, background_weight: 1}
optim: {lr: 1.0e-4, weight_decay: 0.01, batch_size: 2, epochs: 500, lr_drop_fraction: 0.6667}
run: {val_every: 10, num_workers: 2, amp: auto, channels_last: true, tensorboard: auto}
data: {synthetic: {...}, real: {...}}            # passed to the frame sources
```

``init`` (or ``kalicalib train --init``) starts every weight from a kalicalib checkpoint or
release file — ``bundled`` is the shipped model — so that it can be fine-tuned on other
frames; its network and grid must be this config's. The input size may differ (the
network is fully convolutional). ``net.pretrained`` instead loads only an ImageNet encoder.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .court import COURTS, KeypointGrid
from .errors import InputError

SECTIONS = ("seed", "init", "input_size", "net", "grid", "augment", "targets", "loss", "optim",
            "run", "data", "name", "ablation_label", "base")


@dataclass
class LossConfig:
    keypoint_weight: float = 1000.0
    background_weight: float = 1.0


@dataclass
class OptimConfig:
    """AdamW with one step decay: lr × ``lr_drop_factor`` after ``lr_drop_fraction`` of the
    epochs (the paper: 1e-4, ÷10 after 2/3 of 500 epochs, batch 2 per process)."""

    lr: float = 1e-4
    weight_decay: float = 0.01
    batch_size: int = 2
    epochs: int = 500
    lr_drop_fraction: float = 2 / 3
    lr_drop_factor: float = 0.1
    grad_clip_norm: float | None = None

    @property
    def lr_drop_epoch(self) -> int:
        return max(1, int(round(self.epochs * self.lr_drop_fraction)))


@dataclass
class RunConfig:
    """How the run executes (not what it learns).

    ``amp``: "auto" (bf16 where the GPU supports it, else fp16; CUDA only), "bf16", "fp16"
    or "off". ``channels_last`` applies on CUDA only. ``tensorboard``: "auto" (when the
    package is installed), true or false. ``val_max_items`` caps the validation set.
    ``mean_camera_samples``: training frames whose cameras give the fallback camera.
    """

    val_every: int = 10
    num_workers: int = 2
    amp: str = "auto"
    channels_last: bool = True
    tensorboard: str | bool = "auto"
    deterministic: bool = True
    val_max_items: int | None = None
    mean_camera_samples: int = 64
    threads: int | None = None

    def __post_init__(self):
        if self.amp not in ("auto", "bf16", "fp16", "off"):
            raise InputError(f"run.amp: expected auto, bf16, fp16 or off, got {self.amp!r}")
        if self.val_every < 1:
            raise InputError(f"run.val_every: must be ≥ 1, got {self.val_every}")


@dataclass
class TrainConfig:
    """Everything a run needs; ``raw`` keeps the merged mapping (saved in checkpoints)."""

    seed: int = 0
    init: str | None = None
    input_size: tuple[int, int] = (960, 540)
    net: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    augment: dict = field(default_factory=dict)
    targets: dict = field(default_factory=dict)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)
    data: dict = field(default_factory=dict)
    name: str = ""
    ablation_label: str = ""
    raw: dict = field(default_factory=dict)

    # Typed views of the sections owned by other modules (imported lazily: torch-free file).
    def net_config(self):
        from .model import NetConfig

        values = dict(self.net)
        values.setdefault("n_channels", self.keypoint_grid().n_channels)
        return NetConfig.from_dict(values, "config net")

    def keypoint_grid(self) -> KeypointGrid:
        return grid_from_dict(self.grid)

    def augment_config(self):
        from .datasets.augment import AugmentConfig

        return _build(AugmentConfig, self.augment, "augment")

    def targets_config(self):
        from .targets import TargetConfig

        return _build(TargetConfig, self.targets, "targets")

    def grid_meta(self) -> dict:
        """``KeypointGrid`` kwargs with the court by name (what checkpoints store)."""
        grid = self.keypoint_grid()
        out = {f.name: getattr(grid, f.name) for f in dataclasses.fields(grid)}
        out["court"] = grid.court.name
        return out


def _build(cls, values: dict, where: str):
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values or {}) - known)
    if unknown:
        raise InputError(f"config {where}: unknown keys {unknown} (known: {sorted(known)})")
    try:
        return cls(**(values or {}))
    except (TypeError, ValueError) as exc:
        raise InputError(f"config {where}: {exc}") from None


def grid_from_dict(values: dict | None) -> KeypointGrid:
    values = dict(values or {})
    court = values.get("court", "fiba")
    if isinstance(court, str):
        if court not in COURTS:
            raise InputError(f"config grid.court: unknown court {court!r} (known: {sorted(COURTS)})")
        values["court"] = COURTS[court]
    return _build(KeypointGrid, values, "grid")


def deep_merge(base: dict, over: dict) -> dict:
    """``over`` merged into a copy of ``base``; nested mappings merge, other values replace."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: config not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise InputError(f"{path}: unknown sections {unknown} (known: {list(SECTIONS)})")
    return data


def load_raw(path: str | Path, base_override: str | Path | None = None, _seen=()) -> dict:
    """The merged mapping of ``path`` and its ``base:`` chain.

    ``base_override`` replaces the file's own ``base:`` (``kalicalib ablate --base``).
    """
    path = Path(path).resolve()
    if path in _seen:
        raise InputError(f"{path}: circular base: chain")
    data = read_yaml(path)
    base = base_override if base_override is not None else data.get("base")
    data.pop("base", None)
    if base is None:
        return data
    base_path = Path(base) if base_override is not None else path.parent / base
    return deep_merge(load_raw(base_path, None, _seen + (path,)), data)


def config_from_dict(raw: dict, where: str = "config") -> TrainConfig:
    """Validate a merged mapping into a :class:`TrainConfig`."""
    raw = copy.deepcopy(raw)
    raw.pop("base", None)
    size = raw.get("input_size", [960, 540])
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, int) and s > 0 and s % 4 == 0 for s in size)):
        raise InputError(f"{where}: input_size must be [width, height], multiples of 4, got {size}")
    for section in ("net", "grid", "augment", "targets", "data"):
        if not isinstance(raw.get(section, {}), dict):
            raise InputError(f"{where}: section {section!r} must be a mapping")
    config = TrainConfig(
        seed=int(raw.get("seed", 0)), init=_optional_str(raw.get("init"), f"{where}: init"),
        input_size=(int(size[0]), int(size[1])),
        net=raw.get("net", {}), grid=raw.get("grid", {}), augment=raw.get("augment", {}),
        targets=raw.get("targets", {}),
        loss=_build(LossConfig, raw.get("loss", {}), "loss"),
        optim=_build(OptimConfig, raw.get("optim", {}), "optim"),
        run=_build(RunConfig, raw.get("run", {}), "run"),
        data=raw.get("data", {}), name=str(raw.get("name", "")),
        ablation_label=str(raw.get("ablation_label", "")), raw=raw)
    # fail now, not after the first epoch
    config.keypoint_grid(), config.augment_config(), config.targets_config()
    if config.optim.epochs < 1 or config.optim.batch_size < 1:
        raise InputError(f"{where}: optim.epochs and optim.batch_size must be ≥ 1")
    return config


def _optional_str(value, where: str) -> str | None:
    if value is None or isinstance(value, str):
        return value or None
    raise InputError(f"{where}: expected a path or null, got {value!r}")


def load_config(path: str | Path, base_override: str | Path | None = None,
                overrides: dict | None = None) -> TrainConfig:
    """Read a config file (with its ``base:`` chain) and optional overrides mapping."""
    raw = load_raw(path, base_override)
    if overrides:
        raw = deep_merge(raw, overrides)
    raw.setdefault("name", Path(path).stem)
    return config_from_dict(raw, str(path))
