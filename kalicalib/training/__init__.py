"""Training: the config (:mod:`.config`), frames → tensors → loaders (:mod:`.data`), the run's
environment (:mod:`.env`), logs (:mod:`.log`), the loop with exact resume and DDP
(:mod:`.loop`) and the paper's ablation (:mod:`.ablate`). Needs torch."""

from .config import TrainConfig, config_from_dict, load_config, resolve_config_path
from .data import make_sources
from .loop import TrainResult, train
from .validate import evaluate

__all__ = ["TrainConfig", "config_from_dict", "load_config", "resolve_config_path",
           "make_sources", "train", "evaluate", "TrainResult"]
