"""ResNet feature encoder with torchvision's module names, for ImageNet and md4all checkpoints.

The inner ``ResNet`` reproduces torchvision's layout (``conv1``, ``bn1``, ``layer1``..``layer4``,
``fc``; blocks ``conv1``/``bn1``/``conv2``/``bn2``[/``conv3``/``bn3``]/``downsample.{0,1}``), so
torchvision's ``resnet18-f37072fd.pth`` loads strictly into ``ResNetEncoder(18).encoder``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

from md4all.models.weights import load_matching, load_state_dict_source
from md4all.ops import StemMaxPool

STANDARD_WIDTHS = (64, 64, 128, 256, 512)
_DEPTHS: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    18: ("basic", (2, 2, 2, 2)),
    34: ("basic", (3, 4, 6, 3)),
    50: ("bottleneck", (3, 4, 6, 3)),
}


def _downsample(in_ch: int, out_ch: int, stride: int) -> nn.Sequential | None:
    """1x1 strided projection of the shortcut, or None when the shapes already agree."""
    if stride == 1 and in_ch == out_ch:
        return None
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
    )


class BasicBlock(nn.Module):
    """Two 3x3 convs plus an identity (or projected) shortcut; ``[B,C,H,W] -> [B,P,H/s,W/s]``."""

    expansion = 1

    def __init__(self, in_ch: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = _downsample(in_ch, planes, stride)

    def forward(self, x: Tensor) -> Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + shortcut)


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (strided, ResNet v1.5) -> 1x1 x4 block; ``[B,C,H,W] -> [B,4P,H/s,W/s]``."""

    expansion = 4

    def __init__(self, in_ch: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        out_ch = planes * self.expansion
        self.conv1 = nn.Conv2d(in_ch, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out_ch, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(in_ch, out_ch, stride)

    def forward(self, x: Tensor) -> Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + shortcut)


class ResNet(nn.Module):
    """torchvision-named ResNet trunk returning the 5 feature maps the depth/pose heads use.

    ``fc`` (``Linear(C_last, 1000)``), when kept, exists only so that ImageNet and md4all state
    dicts load with their keys; ``forward`` never uses it.
    """

    def __init__(
        self,
        block: type[BasicBlock] | type[Bottleneck],
        blocks_per_stage: Sequence[int],
        stage_widths: Sequence[int],
        in_channels: int,
        keep_fc: bool,
    ) -> None:
        super().__init__()
        stem = stage_widths[0]
        self.conv1 = nn.Conv2d(in_channels, stem, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = StemMaxPool()  # nn.MaxPool2d(3, 2, 1), faster on the CPU (md4all.ops)
        in_ch = stem
        for index, (planes, count) in enumerate(
            zip(stage_widths[1:], blocks_per_stage, strict=True)
        ):
            stride = 1 if index == 0 else 2
            blocks = []
            for b in range(count):
                blocks.append(block(in_ch, planes, stride if b == 0 else 1))
                in_ch = planes * block.expansion
            self.add_module(f"layer{index + 1}", nn.Sequential(*blocks))
        self.fc = nn.Linear(in_ch, 1000) if keep_fc else None
        self._init_weights()

    def _init_weights(self) -> None:
        """torchvision's rule: Kaiming-normal (fan_out, relu) convs, BN weight 1 and bias 0."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> list[Tensor]:
        """``[B,C,H,W]`` -> features at strides 2, 4, 8, 16, 32."""
        f0 = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(self.maxpool(f0))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [f0, f1, f2, f3, f4]


class ResNetEncoder(nn.Module):
    """ResNet-18/34/50 feature encoder for one or several stacked RGB images (spec §6.1, §6.2).

    Args:
        num_layers: 18 or 34 (BasicBlock) or 50 (Bottleneck, expansion 4).
        num_input_images: images stacked along channels; conv1 takes ``3 * num_input_images``.
        stage_widths: stem width then the 4 stage widths (Bottleneck outputs are 4x these).
        blocks_per_stage: blocks in each of the 4 stages; None = the depth's standard counts.
        weights: path or URL of a torchvision ImageNet state dict, loaded strictly. For several
            input images a 3-channel ``conv1.weight`` is repeated along the input channels and
            divided by ``num_input_images`` (Monodepth2's rule).
        keep_fc: keep the unused ``fc`` layer; None = keep it only for the standard widths.

    Input ``[B,3n,H,W]`` (no normalisation inside); output 5 features
    ``[B,num_ch_enc[i],H/2^(i+1),W/2^(i+1)]``.
    """

    def __init__(
        self,
        num_layers: int = 18,
        num_input_images: int = 1,
        stage_widths: Sequence[int] = STANDARD_WIDTHS,
        blocks_per_stage: Sequence[int] | None = None,
        weights: str | None = None,
        keep_fc: bool | None = None,
    ) -> None:
        super().__init__()
        if num_layers not in _DEPTHS:
            raise ValueError(f"num_layers must be one of {sorted(_DEPTHS)}, got {num_layers}")
        if num_input_images < 1:
            raise ValueError(f"num_input_images must be >= 1, got {num_input_images}")
        kind, default_blocks = _DEPTHS[num_layers]
        widths = _positive_ints(stage_widths, 5, "stage_widths")
        blocks = _positive_ints(
            default_blocks if blocks_per_stage is None else blocks_per_stage, 4, "blocks_per_stage"
        )
        block = BasicBlock if kind == "basic" else Bottleneck
        self.num_input_images = int(num_input_images)
        self.num_ch_enc = [widths[0]] + [w * block.expansion for w in widths[1:]]
        self.encoder = ResNet(
            block,
            blocks,
            widths,
            in_channels=3 * self.num_input_images,
            keep_fc=widths == STANDARD_WIDTHS if keep_fc is None else bool(keep_fc),
        )
        if weights is not None:
            self.load_imagenet(weights)

    def load_imagenet(self, source: str | Path) -> None:
        """Strictly load a torchvision ImageNet state dict into ``self.encoder`` (see class doc)."""
        state = load_state_dict_source(source)
        n = self.num_input_images
        conv1 = state.get("conv1.weight")
        if n > 1 and conv1 is not None and conv1.dim() == 4 and conv1.shape[1] == 3:
            state["conv1.weight"] = torch.cat([conv1] * n, dim=1) / n
        if self.encoder.fc is None:
            state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        load_matching(self.encoder, state, strict=True, what=f"ImageNet weights {source}")

    def forward(self, x: Tensor) -> list[Tensor]:
        """``[B,3n,H,W]`` -> list of 5 feature maps (strides 2..32)."""
        expected = 3 * self.num_input_images
        if x.dim() != 4 or x.shape[1] != expected:
            raise ValueError(f"ResNetEncoder expects [B,{expected},H,W], got {list(x.shape)}")
        return self.encoder(x)


def _positive_ints(values: Sequence[int], length: int, name: str) -> tuple[int, ...]:
    """``values`` as a tuple of ``length`` positive ints, else a ValueError naming ``name``."""
    out = tuple(int(v) for v in values)
    if len(out) != length or min(out) < 1:
        raise ValueError(f"{name} must be {length} positive ints, got {list(values)}")
    return out
