"""The KaliCalib network: a ResNet-18 encoder with dilation and non-local blocks, a
transposed-convolution decoder with encoder skips, and a per-pixel classifier.

``KaliCalibNet(config)(x)`` maps images ``x`` (B, 3, H, W), normalised with the ImageNet mean
and std, to **logits** (B, n_channels, H/4, W/4); the softmax over channels is applied by the
caller (the loss uses ``log_softmax``, the registration a softmax). Channel order is the
keypoint grid's (:mod:`kalicalib.court`), the background last.

The encoder keeps torchvision's module layout and parameter names (``conv1``, ``bn1``,
``layer1.0.conv1`` …) under ``model.encoder``, so the ImageNet checkpoint
``resnet18-f37072fd.pth`` loads key for key (:func:`load_pretrained_encoder`). Non-local
blocks live beside the stages (``model.nonlocal3``/``nonlocal4``), never inside them, so no
ImageNet key is shadowed (the official release silently skips layer3.1 and layer4.1).

Where the paper is ambiguous (§3.2: "dilated convolutions with a factor two and non-local
blocks are used in the last two ResNet blocks"), the default follows what the released code
does and what the machine budget favours — see :class:`NetConfig`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .errors import InputError, check_config

IMAGENET_URL = "https://download.pytorch.org/models/resnet18-f37072fd.pth"
CHECKPOINT_FORMAT = "kalicalib-checkpoint-1"
RELEASE_FORMAT = "kalicalib-release-1"


@dataclass
class NetConfig:
    """Architecture options. Defaults: the paper's network, ~14.6 M parameters.

    Args:
        n_channels: output classes: keypoints + background (91 grid + 2 rims + 1 = 94).
        width: channels of the first stage (64 = ResNet-18; smaller only for tests).
        dilation: dilation of the 3×3 convolutions of the last two stages (the paper's 2).
        output_stride: encoder output stride, 32, 16 or 8.

            * **32 (default)**: layer3 and layer4 dilate *and keep their stride 2*, as the
              released code does (its model scored 107.78 cm against the paper's 126.61).
              At 960×540 the non-local blocks attend over 2040 and 510 tokens, so a train
              step stays cheap (shared/README: 8160 tokens cost a 254 MB attention matrix
              and 3× the forward time on CPU).
            * 8: DeepLab-style (the cited Chen et al.): dilation replaces the strides of
              layer3 and layer4; finer features, ~3× the cost with full non-local blocks
              (use ``nonlocal_key_pool=2``).
            * 16: only layer4's stride is replaced.
        nonlocal_stages: stages (3 and/or 4) followed by a non-local block; ``()`` = none.
        nonlocal_position: ``"end"`` (default: after the stage's last block, where its
            receptive field is largest) or ``"middle"`` (between the two blocks, as Wang et
            al. insert them into res4).
        nonlocal_key_pool: max-pool factor of keys and values (Wang et al. §3.3); 1 = none.
        pretrained: ``None``, ``"imagenet"`` or a path to a torchvision ResNet-18 state dict;
            read by :func:`build_model`.
    """

    n_channels: int = 94
    width: int = 64
    dilation: int = 2
    output_stride: int = 32
    nonlocal_stages: tuple[int, ...] = (3, 4)
    nonlocal_position: str = "end"
    nonlocal_key_pool: int = 1
    pretrained: str | None = None

    def __post_init__(self):
        self.nonlocal_stages = tuple(int(s) for s in self.nonlocal_stages)
        checks = [
            (self.n_channels >= 2, f"n_channels: must be ≥ 2, got {self.n_channels}"),
            (self.width >= 2 and self.width % 2 == 0, f"width: must be even ≥ 2, got {self.width}"),
            (self.dilation >= 1, f"dilation: must be ≥ 1, got {self.dilation}"),
            (self.output_stride in (8, 16, 32),
             f"output_stride: must be 8, 16 or 32, got {self.output_stride}"),
            (set(self.nonlocal_stages) <= {3, 4},
             f"nonlocal_stages: only stages 3 and 4, got {self.nonlocal_stages}"),
            (self.nonlocal_position in ("end", "middle"),
             f"nonlocal_position: 'end' or 'middle', got {self.nonlocal_position!r}"),
            (self.nonlocal_key_pool >= 1,
             f"nonlocal_key_pool: must be ≥ 1, got {self.nonlocal_key_pool}"),
        ]
        check_config(checks, "net config")

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["nonlocal_stages"] = list(self.nonlocal_stages)
        return out

    @classmethod
    def from_dict(cls, values: dict | None, where: str = "net config") -> "NetConfig":
        values = dict(values or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InputError(f"{where}: unknown keys {unknown} (known: {sorted(known)})")
        return cls(**values)


# ---------------------------------------------------------------------------------- encoder
class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock (same names), with dilation allowed."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, padding=dilation, dilation=dilation,
                               bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, padding=dilation, dilation=dilation,
                               bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False),
                                            nn.BatchNorm2d(out_ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18Encoder(nn.Module):
    """ResNet-18 without its classifier; ``forward`` returns the four stage outputs.

    Stage strides (relative to the input) are 4, 8 and then as ``output_stride`` asks.
    """

    def __init__(self, width: int = 64, dilation: int = 2, output_stride: int = 32):
        super().__init__()
        w = width
        self.conv1 = nn.Conv2d(3, w, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(w)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        stride3 = 2 if output_stride >= 16 else 1
        stride4 = 2 if output_stride == 32 else 1
        self.layer1 = self._stage(w, w, 1, 1)
        self.layer2 = self._stage(w, 2 * w, 2, 1)
        self.layer3 = self._stage(2 * w, 4 * w, stride3, dilation)
        self.layer4 = self._stage(4 * w, 8 * w, stride4, dilation)
        self.stage_strides = (4, 8, 8 * stride3, 8 * stride3 * stride4)
        self.stage_channels = (w, 2 * w, 4 * w, 8 * w)

    @staticmethod
    def _stage(in_ch: int, out_ch: int, stride: int, dilation: int) -> nn.Sequential:
        return nn.Sequential(BasicBlock(in_ch, out_ch, stride, dilation),
                             BasicBlock(out_ch, out_ch, 1, dilation))

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        return self.maxpool(self.relu(self.bn1(self.conv1(x))))


class NonLocalBlock(nn.Module):
    """Embedded-Gaussian non-local block (Wang et al. 2018), an identity at initialisation.

    ``y = softmax(θ(x)ᵀ φ(x)) g(x)``, ``z = x + BN(W y)``; the BN scale starts at zero
    (Wang et al. §4.1), so a fresh block passes ``x`` through unchanged. Shapes come from
    the tensor, so the block traces for ONNX at any input size.
    """

    def __init__(self, channels: int, key_pool: int = 1):
        super().__init__()
        inner = max(channels // 2, 1)
        self.theta = nn.Conv2d(channels, inner, 1)
        self.phi = nn.Conv2d(channels, inner, 1)
        self.g = nn.Conv2d(channels, inner, 1)
        self.out = nn.Conv2d(inner, channels, 1)
        self.bn = nn.BatchNorm2d(channels)
        nn.init.zeros_(self.bn.weight)
        nn.init.zeros_(self.bn.bias)
        self.key_pool = key_pool

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        query = self.theta(x).flatten(2).transpose(1, 2)  # (B, N, C')
        keys_in = x if self.key_pool == 1 else F.max_pool2d(x, self.key_pool, ceil_mode=True)
        key = self.phi(keys_in).flatten(2)  # (B, C', M)
        value = self.g(keys_in).flatten(2).transpose(1, 2)  # (B, M, C')
        attention = torch.softmax(torch.bmm(query, key), dim=-1)  # (B, N, M)
        y = torch.bmm(attention, value).transpose(1, 2).reshape(b, -1, h, w)
        return x + self.bn(self.out(y))


# ---------------------------------------------------------------------------------- network
class KaliCalibNet(nn.Module):
    """Encoder–decoder heatmap network; ``forward(x (B,3,H,W)) → logits (B,C,H/4,W/4)``.

    H and W must be multiples of 4 (:func:`kalicalib.heatmaps.heatmap_size`). The decoder is
    four transposed convolutions, each followed by ReLU: three bring the features back to
    stride 4 (×2 where the encoder stride halves, ×1 where a dilated stage kept it), each
    output added to the encoder stage of the same stride (additive skips, gradients flow
    through them); the fourth refines at stride 4. A 1×1 convolution gives the logits.
    """

    def __init__(self, config: NetConfig | None = None):
        super().__init__()
        self.config = config = config or NetConfig()
        self.encoder = ResNet18Encoder(config.width, config.dilation, config.output_stride)
        ch = self.encoder.stage_channels
        strides = self.encoder.stage_strides
        self.nonlocal3 = (NonLocalBlock(ch[2], config.nonlocal_key_pool)
                          if 3 in config.nonlocal_stages else None)
        self.nonlocal4 = (NonLocalBlock(ch[3], config.nonlocal_key_pool)
                          if 4 in config.nonlocal_stages else None)
        self.deconv1 = _deconv(ch[3], ch[2], strides[3] // strides[2])
        self.deconv2 = _deconv(ch[2], ch[1], strides[2] // strides[1])
        self.deconv3 = _deconv(ch[1], ch[0], strides[1] // strides[0])
        self.deconv4 = _deconv(ch[0], ch[0], 1)
        self.relu = nn.ReLU(inplace=True)
        self.classifier = nn.Conv2d(ch[0], config.n_channels, 1)

    def _stage(self, stage: nn.Sequential, block: NonLocalBlock | None,
               x: torch.Tensor) -> torch.Tensor:
        middle = block is not None and self.config.nonlocal_position == "middle"
        for i, layer in enumerate(stage):
            x = layer(x)
            if middle and i == 0:
                x = block(x)
        return block(x) if block is not None and not middle else x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        enc = self.encoder
        f1 = enc.layer1(enc.stem(x))
        f2 = enc.layer2(f1)
        f3 = self._stage(enc.layer3, self.nonlocal3, f2)
        f4 = self._stage(enc.layer4, self.nonlocal4, f3)
        y = self._up(self.deconv1, f4, f3)
        y = self._up(self.deconv2, y, f2)
        y = self._up(self.deconv3, y, f1)
        y = self.relu(self.deconv4(y))
        return self.classifier(y)

    def _up(self, deconv: nn.ConvTranspose2d, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        # ×2 deconvs give 2n; an odd-sized skip (ceil-rounded strides) is one smaller
        y = self.relu(deconv(x))[:, :, : skip.shape[2], : skip.shape[3]]
        return y + skip


def _deconv(in_ch: int, out_ch: int, scale: int) -> nn.ConvTranspose2d:
    if scale == 2:
        return nn.ConvTranspose2d(in_ch, out_ch, 4, stride=2, padding=1)
    return nn.ConvTranspose2d(in_ch, out_ch, 3, stride=1, padding=1)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# ------------------------------------------------------------------------ pretrained weights
def _read_state_dict(path, what: str, map_location="cpu") -> dict:
    path_text = str(path)
    if not Path(path_text).is_file():
        raise InputError(f"{path_text}: {what} not found")
    try:
        data = torch.load(path_text, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds for corrupt files
        raise InputError(f"{path_text}: not a readable PyTorch file "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path_text}: expected a dict, got {type(data).__name__}")
    return data


def imagenet_state_dict() -> dict:
    """The torchvision ImageNet ResNet-18 weights through torch.hub (cached after one download)."""
    try:
        return torch.hub.load_state_dict_from_url(IMAGENET_URL, map_location="cpu",
                                                  progress=True, check_hash=True)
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
        state = _read_state_dict(path, "pretrained weights")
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


# ---------------------------------------------------------------------------------- checkpoints
def load_checkpoint(path, map_location="cpu") -> tuple[KaliCalibNet, dict]:
    """Read a training checkpoint or a release file → ``(model in eval mode, meta)``.

    ``meta`` holds ``"net"`` (NetConfig as dict), ``"grid"`` (``KeypointGrid`` kwargs),
    ``"input_size"`` [W, H] and optionally ``"mean_camera"`` (a challenge-format dict).
    Release weights are fp16 and are cast back to float32.
    """
    data = _read_state_dict(path, "checkpoint", map_location)
    if data.get("format") not in (CHECKPOINT_FORMAT, RELEASE_FORMAT) or "model" not in data:
        raise InputError(f"{path}: not a kalicalib checkpoint (format {data.get('format')!r})")
    meta = data.get("meta") or {}
    for key in ("net", "grid", "input_size"):
        if key not in meta:
            raise InputError(f"{path}: checkpoint meta lacks {key!r}")
    net = NetConfig.from_dict({**meta["net"], "pretrained": None}, f"{path}: meta.net")
    model = KaliCalibNet(net)
    state = {k: v.float() if v.is_floating_point() else v for k, v in data["model"].items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{path}: weights do not match meta.net "
                         f"({str(exc).splitlines()[0][:200]})") from None
    return model.eval(), meta


def save_release(model: KaliCalibNet, meta: dict, path, fp16: bool = True) -> None:
    """Write a weights-only file (state dict, fp16 by default, + meta) for inference.

    Written atomically; read back with :func:`load_checkpoint`.
    """
    from .errors import atomic_output

    unwrapped = getattr(model, "module", model)
    state = {k: (v.detach().half() if fp16 and v.is_floating_point() else v.detach()).cpu()
             for k, v in unwrapped.state_dict().items()}
    with atomic_output(path, "wb") as handle:
        torch.save({"format": RELEASE_FORMAT, "model": state, "meta": meta}, handle)


__all__ = ["NetConfig", "KaliCalibNet", "NonLocalBlock", "ResNet18Encoder", "build_model",
           "load_pretrained_encoder", "load_checkpoint", "save_release", "count_parameters"]
