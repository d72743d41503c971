"""Weights files: torchvision ImageNet encoders, training checkpoints, release files.

A training checkpoint (``format: kalicalib-checkpoint-1``) holds the weights, the meta of
:mod:`kalicalib.network.meta`, and the run state (optimizer, scheduler, AMP scaler, RNG,
history, config); a release file (``kalicalib-release-1``) only fp16 weights and meta.
Both load with :func:`load_checkpoint`; every file is read with ``weights_only=True`` (no
pickle) and written atomically.
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import torch

from ..court import KeypointGrid
from ..errors import InputError, one_line
from ..files import atomic_output
from .config import NetConfig
from .meta import CHECKPOINT_FORMAT, RELEASE_FORMAT, ModelMeta, weights_path
from .model import KaliCalibNet

IMAGENET_URL = "https://download.pytorch.org/models/resnet18-f37072fd.pth"


def read_state_dict(path, what: str, map_location="cpu") -> dict:
    """``torch.load`` of a dict (``weights_only``: no pickle); bad files raise InputError."""
    path_text = str(path)
    if not Path(path_text).is_file():
        raise InputError(f"{path_text}: {what} not found")
    try:
        data = _load_weights_only(path_text, map_location)
    except InputError as exc:
        raise InputError(f"{path_text}: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path_text}: expected a dict, got {type(data).__name__}")
    return data


def _load_weights_only(path: str, map_location):
    """``torch.load(weights_only=True)``; torch's errors become one-line InputErrors that
    do not repeat its advice to load the file with pickle."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # its pickle-protocol notice
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise InputError("refused: it holds pickled objects, not plain weights (kalicalib "
                         "loads tensors only, never code)") from None
    except Exception as exc:  # torch raises many kinds for corrupt files
        detail = one_line(exc)
        raise InputError(f"not a readable PyTorch file ({type(exc).__name__}"
                         f"{': ' + detail if detail else ''})") from None


def imagenet_state_dict() -> dict:
    """The torchvision ImageNet ResNet-18 weights through torch.hub (cached after one download)."""
    try:
        return torch.hub.load_state_dict_from_url(IMAGENET_URL, map_location="cpu",
                                                  progress=True, check_hash=True,
                                                  weights_only=True)
    except pickle.UnpicklingError:  # a planted file in the hub cache: never run its code
        raise InputError(f"pretrained 'imagenet': the cached {IMAGENET_URL.rsplit('/', 1)[-1]} "
                         f"in {torch.hub.get_dir()} holds pickled objects, not plain weights; "
                         "delete it") from None
    except Exception as exc:
        raise InputError(
            f"pretrained 'imagenet': cannot download {IMAGENET_URL} ({type(exc).__name__}); "
            "offline, pass --pretrained PATH to a local resnet18-f37072fd.pth") from None


def load_pretrained_encoder(model: KaliCalibNet, path) -> tuple[list[str], list[str]]:
    """Load a torchvision-format ResNet-18 state dict into ``model.encoder``.

    Args:
        path: a ``.pth`` file, ``"imagenet"`` (torch.hub download), or an in-memory state
            dict. Keys may carry a ``module.`` prefix (DDP) and include ``fc.*`` (ignored).
    Returns:
        ``(loaded_keys, missing_keys)``: encoder keys taken from the file, and encoder keys
        the file lacks or holds with another shape (these keep their initial values).
    """
    if isinstance(path, dict):
        state = path
    elif str(path) == "imagenet":
        state = imagenet_state_dict()
    else:
        state = read_state_dict(path, "pretrained weights")
    state = {k.removeprefix("module."): v for k, v in state.items()}
    own = model.encoder.state_dict()
    usable = {k: v for k, v in state.items()
              if k in own and torch.is_tensor(v) and v.shape == own[k].shape}
    if not any(not k.endswith("num_batches_tracked") for k in usable):
        raise InputError(f"{path if not isinstance(path, dict) else 'state dict'}: no ResNet-18 "
                         "encoder key matches (expected torchvision names like layer1.0.conv1.weight)")
    model.encoder.load_state_dict(usable, strict=False)
    return sorted(usable), sorted(set(own) - set(usable))


def build_model(config: NetConfig) -> tuple[KaliCalibNet, dict]:
    """A fresh network; loads ``config.pretrained`` into the encoder when set.

    Returns ``(model, report)`` with ``report = {"loaded": [...], "missing": [...]}``.
    """
    model = KaliCalibNet(config)
    report = {"loaded": [], "missing": []}
    if config.pretrained:
        report["loaded"], report["missing"] = load_pretrained_encoder(model, config.pretrained)
    return model, report


def _read_weights(path, what: str, map_location="cpu") -> dict:
    """:func:`read_state_dict` of a kalicalib checkpoint or release file (else InputError)."""
    data = read_state_dict(path, what, map_location)
    if data.get("format") not in (CHECKPOINT_FORMAT, RELEASE_FORMAT) or "model" not in data:
        raise InputError(f"{path}: not a kalicalib checkpoint (format {data.get('format')!r})")
    return data


def load_checkpoint(path, map_location="cpu") -> tuple[KaliCalibNet, dict]:
    """Read a training checkpoint or a release file → ``(model in eval mode, meta)``.

    ``meta`` is the stored mapping (see :class:`~kalicalib.network.meta.ModelMeta`, which
    validates it here). Release weights are fp16 and are cast back to float32.
    """
    data = _read_weights(path, "checkpoint", map_location)
    meta = data.get("meta") or {}
    model = KaliCalibNet(ModelMeta.from_dict(meta, str(path)).net)
    state = {k: v.float() if v.is_floating_point() else v for k, v in data["model"].items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{path}: weights do not match meta.net ({one_line(exc)})") from None
    return model.eval(), meta


def load_init(model: KaliCalibNet, init, grid: KeypointGrid) -> Path:
    """Load every weight of ``model`` from ``init`` (a checkpoint, a release file or
    ``"bundled"``) for fine-tuning; its network and grid must be ``model``'s and ``grid``.

    Returns the path read.
    """
    path = weights_path(init)
    source, meta = load_checkpoint(path)
    ModelMeta.from_dict(meta, str(path)).check_compatible(model.config, grid, f"init {path}")
    model.load_state_dict(source.state_dict())
    return path


def _state_dict(model: torch.nn.Module, fp16: bool = False) -> dict:
    unwrapped = getattr(model, "module", model)  # DDP
    return {k: (v.detach().half() if fp16 and v.is_floating_point() else v.detach()).cpu()
            for k, v in unwrapped.state_dict().items()}


def save_checkpoint(path, model: torch.nn.Module, meta: dict, **state) -> None:
    """Write a training checkpoint: weights, meta and the run ``state`` (optimizer, ...)."""
    with atomic_output(path, "wb") as handle:
        torch.save({"format": CHECKPOINT_FORMAT, "model": _state_dict(model), "meta": meta,
                    **state}, handle)


def save_release(model: torch.nn.Module, meta: dict, path, fp16: bool = True) -> None:
    """Write a weights-only file (state dict, fp16 by default, + meta) for inference.

    Written atomically; read back with :func:`load_checkpoint`.
    """
    with atomic_output(path, "wb") as handle:
        torch.save({"format": RELEASE_FORMAT, "model": _state_dict(model, fp16), "meta": meta},
                   handle)


def with_meta(src, dst, changes: dict) -> Path:
    """Copy the weights file ``src`` to ``dst`` with its meta updated by ``changes`` (the
    tensors byte for byte), atomically; returns ``dst``."""
    data = _read_weights(src, "weights")
    data["meta"] = {**(data.get("meta") or {}), **changes}
    with atomic_output(dst, "wb") as handle:
        torch.save(data, handle)
    return Path(dst)


__all__ = ["read_state_dict", "imagenet_state_dict", "load_pretrained_encoder", "build_model",
           "load_checkpoint", "load_init", "save_checkpoint", "save_release", "with_meta"]
