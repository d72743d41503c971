"""The network's architecture options, importable without torch (configs, checkpoint meta)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..errors import check_config, from_mapping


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
              step stays cheap (measured on the 2-core CPU: output stride 8, 8160 tokens,
              costs a 254 MB attention matrix and 3× the forward time).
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
        return from_mapping(cls, values, where)
