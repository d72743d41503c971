"""Training configuration: YAML files with ``base:`` inheritance → :class:`TrainConfig`.

A config file is a mapping with the sections below; any section or key may be left out
(defaults are the paper's recipe, §4.2). ``base: other.yaml`` (relative to the file) is
read first and this file's keys are merged over it, section by section, so an ablation
config holds only what it changes.

```yaml
seed: 0
init: null                      # whole-network weights to start from (fine-tuning), see below
input_size: [960, 540]          # (width, height) px of the network input
net: {...}                      # kalicalib.network.config.NetConfig
grid: {sampling: perspective, with_rims: true}   # kalicalib.court.KeypointGrid
augment: {flip: true, color_jitter: true}        # kalicalib.datasets.augment.AugmentConfig
targets: {radius_hm: 2.5}                        # kalicalib.datasets.targets.TargetConfig
loss: {keypoint_weight: 1000, background_weight: 1}
optim: {lr: 1.0e-4, weight_decay: 0.01, batch_size: 2, epochs: 500, lr_drop_fraction: 0.6667}
run: {val_every: 10, num_workers: 2, amp: auto, channels_last: true, tensorboard: auto}
data: {synthetic: {...}, real: {...}}            # SyntheticData, RealData below
```

Each section is parsed once, into the typed fields of :class:`TrainConfig`; an unknown key
is an error naming the section and the known keys. Configs ship with the package
(:data:`CONFIG_DIR`, e.g. ``kalicalib/configs/paper.yaml``); :func:`resolve_config_path`
finds one by name (``paper``, ``ablation/no_flip``).

``init`` (or ``kalicalib train --init``) starts every weight from a kalicalib checkpoint or
release file — ``bundled`` is the shipped model — so that it can be fine-tuned on other
frames; its network and grid must be this config's. The input size may differ (the
network is fully convolutional). ``net.pretrained`` instead loads only an ImageNet encoder.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..challenge import CHALLENGE_SIZE
from ..court import KeypointGrid, court_named
from ..datasets.augment import AugmentConfig
from ..datasets.targets import TargetConfig
from ..errors import InputError, check_config, from_mapping, one_line
from ..files import quoted
from ..network.config import NetConfig

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
SECTIONS = ("seed", "init", "input_size", "net", "grid", "augment", "targets", "loss", "optim",
            "run", "data", "name", "ablation_label", "base")


@dataclass
class LossConfig:
    keypoint_weight: float = 1000.0
    background_weight: float = 1.0

    def __post_init__(self):
        check_config([(self.keypoint_weight > 0 and self.background_weight > 0,
                       "keypoint_weight and background_weight must be positive, got "
                       f"{self.keypoint_weight}, {self.background_weight}")], "loss")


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

    def __post_init__(self):
        check_config([
            (self.lr >= 0, f"lr must be ≥ 0, got {self.lr}"),
            (self.weight_decay >= 0, f"weight_decay must be ≥ 0, got {self.weight_decay}"),
            (self.batch_size >= 1, f"batch_size must be ≥ 1, got {self.batch_size}"),
            (self.epochs >= 1, f"epochs must be ≥ 1, got {self.epochs}"),
            (0 < self.lr_drop_fraction <= 1,
             f"lr_drop_fraction must be in (0, 1], got {self.lr_drop_fraction}"),
            (self.lr_drop_factor > 0, f"lr_drop_factor must be positive, got {self.lr_drop_factor}"),
            (self.grad_clip_norm is None or self.grad_clip_norm > 0,
             f"grad_clip_norm must be positive or null, got {self.grad_clip_norm}"),
        ], "optim")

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
        check_config([
            (self.amp in ("auto", "bf16", "fp16", "off"),
             f"amp: expected auto, bf16, fp16 or off, got {self.amp!r}"),
            (self.val_every >= 1, f"val_every: must be ≥ 1, got {self.val_every}"),
            (self.num_workers >= 0, f"num_workers: must be ≥ 0, got {self.num_workers}"),
            (self.tensorboard in ("auto", True, False, "true", "false"),
             f"tensorboard: expected auto, true or false, got {self.tensorboard!r}"),
            (self.val_max_items is None or self.val_max_items >= 1,
             f"val_max_items: must be ≥ 1 or null, got {self.val_max_items}"),
            (self.mean_camera_samples >= 0,
             f"mean_camera_samples: must be ≥ 0, got {self.mean_camera_samples}"),
            (self.threads is None or self.threads >= 1,
             f"threads: must be ≥ 1 or null, got {self.threads}"),
        ], "run")


@dataclass
class SyntheticData:
    """Synthetic train/val frames (``data.synthetic``).

    * ``train_frames`` / ``val_frames``: frames per epoch (train frames change every epoch;
      the val frames stay those of epoch 0, seeded apart);
    * ``size``: render size (W, H), default the input size;
    * ``poses`` / ``val_poses``: a challenge-format pose JSON or a list of them (their views
      pooled), or null for the built-in pose sampler;
    * ``pool_share``: with ``poses``, the share of train frames cut from the pose pool, the
      rest from the sampler (1.0 = pool only); ``pool_flip`` / ``pool_rezoom`` multiply the
      pool (:class:`~kalicalib.synthetic.PosePool`);
    * ``appearance``: the appearance families drawn (``train``; ``holdout`` and ``harsh`` are
      for evaluation: a model trained on them has no unseen families left to be judged on);
    * ``courts``: court name → share of the frames (``{fiba: 1}``; e.g. ``{fiba: 0.5, nba:
      0.25, ncaa: 0.25}``). One network serves them all: the grid's channel layout is the same,
      each frame's targets come from its own court; pose-pool cameras are moved to face the
      centre of the larger court;
    * ``pool_lens``: pose-pool views get lens distortion as the sampler's (``appearance``'s
      probability and k1 range); off: the pool's own lenses only.
    """

    train_frames: int = 480
    val_frames: int = 164
    size: tuple[int, int] | None = None
    arena_pool: int = 16
    poses: str | list[str] | None = None
    val_poses: str | list[str] | None = None
    pool_share: float = 1.0
    pool_flip: bool = False
    pool_rezoom: tuple[float, float] | None = None
    appearance: str = "train"
    courts: dict[str, float] = field(default_factory=lambda: {"fiba": 1.0})
    pool_lens: bool = False

    def __post_init__(self):
        self.courts = {str(k): float(v) for k, v in dict(self.courts).items()}
        for name in self.courts:
            court_named(name)
        check_config([
            (all(v >= 0 for v in self.courts.values()) and sum(self.courts.values()) > 0,
             f"courts: shares must be ≥ 0 with a positive sum, got {self.courts}"),
            (0.0 <= self.pool_share <= 1.0, f"pool_share: must lie in [0, 1], got {self.pool_share}"),
            (self.train_frames >= 1 and self.val_frames >= 0 and self.arena_pool >= 1,
             f"need train_frames ≥ 1, val_frames ≥ 0, arena_pool ≥ 1, got {self.train_frames}, "
             f"{self.val_frames}, {self.arena_pool}"),
            (self.size is None or min(self.size) >= 16, f"size: at least 16 px, got {self.size}"),
            (self.pool_rezoom is None or 0 < self.pool_rezoom[0] <= self.pool_rezoom[1],
             f"pool_rezoom: need 0 < lo ≤ hi, got {self.pool_rezoom}"),
            (self.appearance in ("train", "holdout", "harsh"),
             f"appearance: train, holdout or harsh, got {self.appearance!r}"),
        ], "data.synthetic")
        self.size = tuple(self.size) if self.size else None
        self.pool_rezoom = tuple(self.pool_rezoom) if self.pool_rezoom else None


@dataclass
class RealData:
    """The real dataset's challenge views (``data.real``): ``distortion`` is ``"challenge"``
    (the benchmark's raw lens, kc = 0) or ``"undistort"``."""

    distortion: str = "challenge"


@dataclass
class DataConfig:
    synthetic: SyntheticData = field(default_factory=SyntheticData)
    real: RealData = field(default_factory=RealData)


@dataclass
class TrainConfig:
    """Everything a run needs, typed; ``raw`` keeps the merged mapping (saved in checkpoints)."""

    seed: int = 0
    init: str | None = None
    input_size: tuple[int, int] = CHALLENGE_SIZE
    net: NetConfig = field(default_factory=NetConfig)
    grid: KeypointGrid = field(default_factory=KeypointGrid)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    targets: TargetConfig = field(default_factory=TargetConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)
    data: DataConfig = field(default_factory=DataConfig)
    name: str = ""
    ablation_label: str = ""
    raw: dict = field(default_factory=dict)

    def meta(self) -> dict:
        """The weights-file meta of this config's network (:mod:`kalicalib.network.meta`);
        ``courts`` lists the courts it is trained on (synthetic frames; the real data is FIBA)."""
        courts = [name for name, share in self.data.synthetic.courts.items() if share > 0]
        return {"net": {**self.net.as_dict(), "pretrained": None}, "grid": self.grid.as_dict(),
                "input_size": list(self.input_size), "normalize": "imagenet",
                "courts": sorted(courts)}


def _build(cls, values, where: str):
    return from_mapping(cls, values, f"config {where}")


def deep_merge(base: dict, over: dict) -> dict:
    """``over`` merged into a copy of ``base``; nested mappings merge, other values replace."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def resolve_config_path(path: str | Path) -> Path:
    """``path`` itself when it exists, else the bundled config of that name: ``paper``,
    ``paper.yaml`` or ``ablation/no_flip`` (from :data:`CONFIG_DIR`)."""
    path = Path(path)
    if path.is_file():
        return path
    bundled = CONFIG_DIR / (path if path.suffix else path.with_suffix(".yaml"))
    if bundled.is_file() and ".." not in path.parts:
        return bundled
    known = sorted(p.relative_to(CONFIG_DIR).with_suffix("").as_posix()
                   for p in CONFIG_DIR.rglob("*.yaml"))
    raise InputError(f"{quoted(path)}: config not found (bundled configs: {', '.join(known)})")


def read_yaml(path: str | Path) -> dict:
    path = resolve_config_path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{quoted(path)}: not valid YAML ({one_line(exc, 120)})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{quoted(path)}: cannot be read as text ({one_line(exc, 120)})") from None
    if not isinstance(data, dict):
        raise InputError(f"{quoted(path)}: expected a mapping at the top level, got "
                         f"{type(data).__name__}")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise InputError(f"{quoted(path)}: unknown sections {unknown} (known: {list(SECTIONS)})")
    return data


def load_raw(path: str | Path, base_override: str | Path | None = None, _seen=()) -> dict:
    """The merged mapping of ``path`` and its ``base:`` chain.

    ``base_override`` replaces the file's own ``base:`` (``kalicalib ablate --base``).
    """
    path = resolve_config_path(path).resolve()
    if path in _seen:
        raise InputError(f"{quoted(path)}: circular base: chain")
    data = read_yaml(path)
    base = base_override if base_override is not None else data.get("base")
    data.pop("base", None)
    if base is None:
        return data
    base_path = Path(base) if base_override is not None else path.parent / base
    return deep_merge(load_raw(base_path, None, _seen + (path,)), data)


def config_from_dict(raw: dict, where: str = "config") -> TrainConfig:
    """Validate a merged mapping into a :class:`TrainConfig` (every section parsed here)."""
    raw = copy.deepcopy(raw)
    raw.pop("base", None)
    size = raw.get("input_size", list(CHALLENGE_SIZE))
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, int) and s > 0 and s % 4 == 0 for s in size)):
        raise InputError(f"{where}: input_size must be [width, height], multiples of 4, got {size}")
    for section in ("net", "grid", "augment", "targets", "data"):
        if not isinstance(raw.get(section, {}), dict):
            raise InputError(f"{where}: section {section!r} must be a mapping")
    grid = KeypointGrid.from_dict(raw.get("grid"), "config grid")
    data = raw.get("data", {})
    unknown = sorted(set(data) - {"synthetic", "real"})
    if unknown:
        raise InputError(f"config data: unknown keys {unknown} (known: ['real', 'synthetic'])")
    seed = raw.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise InputError(f"{where}: seed must be a whole number ≥ 0, got {seed!r}")
    return TrainConfig(
        seed=seed, init=_optional_str(raw.get("init"), f"{where}: init"),
        input_size=(int(size[0]), int(size[1])),
        net=_build(NetConfig, {"n_channels": grid.n_channels, **raw.get("net", {})}, "net"),
        grid=grid,
        augment=_build(AugmentConfig, raw.get("augment"), "augment"),
        targets=_build(TargetConfig, raw.get("targets"), "targets"),
        loss=_build(LossConfig, raw.get("loss"), "loss"),
        optim=_build(OptimConfig, raw.get("optim"), "optim"),
        run=_build(RunConfig, raw.get("run"), "run"),
        data=DataConfig(_build(SyntheticData, data.get("synthetic"), "data.synthetic"),
                        _build(RealData, data.get("real"), "data.real")),
        name=str(raw.get("name", "")), ablation_label=str(raw.get("ablation_label", "")),
        raw=raw)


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
