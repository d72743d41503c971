"""The KaliCalib network: a ResNet-18 encoder with dilation and non-local blocks, a
transposed-convolution decoder with encoder skips, and a per-pixel classifier.

``KaliCalibNet(config)(x)`` maps images ``x`` (B, 3, H, W), normalised with the ImageNet mean
and std, to **logits** (B, n_channels, H/4, W/4); the softmax over channels is applied by the
caller (the loss uses ``log_softmax``, the registration a softmax). Channel order is the
keypoint grid's (:mod:`kalicalib.court`), the background last.

The encoder keeps torchvision's module layout and parameter names (``conv1``, ``bn1``,
``layer1.0.conv1`` …) under ``model.encoder``, so the ImageNet checkpoint
``resnet18-f37072fd.pth`` loads key for key (:func:`kalicalib.network.weights.load_pretrained_encoder`). Non-local
blocks live beside the stages (``model.nonlocal3``/``nonlocal4``), never inside them, so no
ImageNet key is shadowed (the official release silently skips layer3.1 and layer4.1).

Where the paper is ambiguous (§3.2: "dilated convolutions with a factor two and non-local
blocks are used in the last two ResNet blocks"), the default follows what the released code
does and what the machine budget favours — see :class:`NetConfig`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import NetConfig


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


__all__ = ["NetConfig", "KaliCalibNet", "NonLocalBlock", "ResNet18Encoder", "count_parameters"]
