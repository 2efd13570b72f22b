"""EfficientNet encoder with the state-dict names of ``tf_efficientnet_b5_ap`` (spec A.2, A.2.1).

The module layout follows gen-efficientnet / timm (``conv_stem``, ``bn1``,
``blocks.<stage>.<block>`` with depthwise-separable layers ``conv_dw, bn1, se.conv_reduce,
se.conv_expand, conv_pw, bn2`` and inverted-residual layers ``conv_pw, bn1, conv_dw, bn2, se.*,
conv_pwl, bn3``, then ``conv_head``, ``bn2`` and an optional ``classifier``), so the AdvProp B5
file ``tf_efficientnet_b5_ap-9e82fae8.pth`` loads strictly into ``EfficientNet()`` (its classifier
is dropped unless ``keep_classifier``).

TensorFlow details of the ``tf_`` weights: BatchNorm eps 1e-3 (momentum 0.1) and "same" padding
(static and symmetric for stride 1, dynamic TF padding for stride 2). No dropout, no drop-connect.
The width / depth multipliers scale the EfficientNet-B0 stages (B5: 1.6 / 2.2); small values give a
tiny CPU encoder with the same taps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch.nn.functional as F
from torch import Tensor, nn

from md4all.models.weights import load_matching, load_state_dict_source

# EfficientNet-B0 stages: block kind, repeats, kernel, stride, expansion, output channels.
B0_STAGES: tuple[tuple[str, int, int, int, int, int], ...] = (
    ("ds", 1, 3, 1, 1, 16),
    ("ir", 2, 3, 2, 6, 24),
    ("ir", 2, 5, 2, 6, 40),
    ("ir", 3, 3, 2, 6, 80),
    ("ir", 3, 5, 1, 6, 112),
    ("ir", 4, 5, 2, 6, 192),
    ("ir", 1, 3, 1, 6, 320),
)
B0_STEM, B0_HEAD = 32, 1280
# AdaBins' decoder reads the outputs of stages 0, 1, 2 and 4 and the raw conv_head (spec A.2).
TAP_STAGES = (0, 1, 2, 4)
BN_EPS_TF = 1e-3


def round_channels(channels: float, multiplier: float = 1.0, divisor: int = 8) -> int:
    """Scaled channel count rounded to a multiple of ``divisor``, never more than 10 % below."""
    value = channels * multiplier
    rounded = max(divisor, int(value + divisor / 2) // divisor * divisor)
    if rounded < 0.9 * value:
        rounded += divisor
    return int(rounded)


def round_repeats(repeats: int, multiplier: float = 1.0) -> int:
    """Scaled block count of a stage: ``ceil(repeats * multiplier)`` (B5: 1->3, 2->5, 4->9)."""
    return int(math.ceil(repeats * multiplier))


def tf_same_pad(x: Tensor, kernel: int, stride: int, dilation: int = 1) -> Tensor:
    """Pad ``[B,C,H,W]`` as TensorFlow's "SAME": total ``max((ceil(n/s)-1)s + (k-1)d + 1 - n, 0)``
    per axis, the smaller half before (left/top), the larger after."""
    pads = []
    for size in (x.shape[-1], x.shape[-2]):  # F.pad order: last dim first
        total = max((math.ceil(size / stride) - 1) * stride + (kernel - 1) * dilation + 1 - size, 0)
        pads += [total // 2, total - total // 2]
    return F.pad(x, pads) if any(pads) else x


class Conv2dSame(nn.Conv2d):
    """``nn.Conv2d`` with TF "same" padding: static for stride 1, dynamic otherwise.

    A subclass of ``nn.Conv2d`` so its parameters keep the plain ``weight`` / ``bias`` names.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int = 1, groups: int = 1,
                 bias: bool = False) -> None:
        self.dynamic = stride > 1
        padding = 0 if self.dynamic else (kernel - 1) // 2
        super().__init__(in_ch, out_ch, kernel, stride=stride, padding=padding, groups=groups,
                         bias=bias)

    def forward(self, x: Tensor) -> Tensor:
        if self.dynamic:
            x = tf_same_pad(x, self.kernel_size[0], self.stride[0], self.dilation[0])
        return super().forward(x)


class SqueezeExcite(nn.Module):
    """Channel gate ``x * sigmoid(expand(silu(reduce(mean_hw(x)))))``, ``[B,C,H,W]`` in and out."""

    def __init__(self, channels: int, reduced: int) -> None:
        super().__init__()
        self.conv_reduce = nn.Conv2d(channels, reduced, 1, bias=True)
        self.act = nn.SiLU()
        self.conv_expand = nn.Conv2d(reduced, channels, 1, bias=True)

    def forward(self, x: Tensor) -> Tensor:
        gate = self.conv_expand(self.act(self.conv_reduce(x.mean((2, 3), keepdim=True))))
        return x * gate.sigmoid()


class DepthwiseSeparable(nn.Module):
    """Depthwise conv -> BN -> SiLU -> SE -> 1x1 conv -> BN (no act), identity skip if it fits."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int, se_ratio: float,
                 bn_eps: float, bn_momentum: float) -> None:
        super().__init__()
        self.conv_dw = Conv2dSame(in_ch, in_ch, kernel, stride, groups=in_ch)
        self.bn1 = nn.BatchNorm2d(in_ch, eps=bn_eps, momentum=bn_momentum)
        self.act1 = nn.SiLU()
        self.se = SqueezeExcite(in_ch, max(1, round(in_ch * se_ratio)))
        self.conv_pw = nn.Conv2d(in_ch, out_ch, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch, eps=bn_eps, momentum=bn_momentum)
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x: Tensor) -> Tensor:
        out = self.se(self.act1(self.bn1(self.conv_dw(x))))
        out = self.bn2(self.conv_pw(out))
        return out + x if self.residual else out


class InvertedResidual(nn.Module):
    """1x1 expand -> BN -> SiLU -> depthwise -> BN -> SiLU -> SE -> 1x1 project -> BN.

    The SE bottleneck is ``se_ratio`` x the block's *input* channels (spec A.2).
    """

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int, expansion: int,
                 se_ratio: float, bn_eps: float, bn_momentum: float) -> None:
        super().__init__()
        mid = round_channels(in_ch * expansion)
        self.conv_pw = nn.Conv2d(in_ch, mid, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(mid, eps=bn_eps, momentum=bn_momentum)
        self.act1 = nn.SiLU()
        self.conv_dw = Conv2dSame(mid, mid, kernel, stride, groups=mid)
        self.bn2 = nn.BatchNorm2d(mid, eps=bn_eps, momentum=bn_momentum)
        self.act2 = nn.SiLU()
        self.se = SqueezeExcite(mid, max(1, round(in_ch * se_ratio)))
        self.conv_pwl = nn.Conv2d(mid, out_ch, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_ch, eps=bn_eps, momentum=bn_momentum)
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x: Tensor) -> Tensor:
        out = self.act1(self.bn1(self.conv_pw(x)))
        out = self.se(self.act2(self.bn2(self.conv_dw(out))))
        out = self.bn3(self.conv_pwl(out))
        return out + x if self.residual else out


@dataclass(frozen=True)
class StageSpec:
    """One scaled stage: block kind, repeats, kernel, first stride, expansion, output channels."""

    kind: str
    repeats: int
    kernel: int
    stride: int
    expansion: int
    channels: int


def scaled_stages(width_multiplier: float, depth_multiplier: float) -> list[StageSpec]:
    """The B0 stages scaled by the multipliers (B5 = 1.6 / 2.2: widths 24..512, 39 blocks)."""
    return [
        StageSpec(kind, round_repeats(r, depth_multiplier), k, s, e,
                  round_channels(c, width_multiplier))
        for kind, r, k, s, e, c in B0_STAGES
    ]


class EfficientNet(nn.Module):
    """EfficientNet trunk (``tf_efficientnet_b5_ap`` by default) returning AdaBins' five taps.

    Args:
        width_multiplier, depth_multiplier: scaling of the B0 stages (B5: 1.6 and 2.2).
        head_channels: width of ``conv_head``; ``None``: ``round_channels(1280, width)`` (B5: 2048).
        se_ratio: squeeze-excite bottleneck relative to a block's input channels.
        bn_eps, bn_momentum: BatchNorm settings (TF weights: 1e-3 and PyTorch's 0.1).
        keep_classifier: keep ``classifier`` (``Linear(head, num_classes)``), unused by
            ``forward``; AdaBins replaces it by an identity, so the default drops it.
        num_classes: classifier outputs.
        weights: path or URL of an ImageNet state dict with the public key names (e.g.
            ``tf_efficientnet_b5_ap-9e82fae8.pth``), loaded strictly (its classifier is dropped
            when this module has none).

    Input ``[B,3,H,W]`` (normalised outside); output: the features after stages 0, 1, 2 and 4 and
    the raw ``conv_head`` output (before ``bn2`` and the activation, as AdaBins reads it) at
    strides 2, 4, 8, 16, 32 with :attr:`feature_channels` channels (B5: 24, 40, 64, 176, 2048).
    """

    def __init__(
        self,
        width_multiplier: float = 1.6,
        depth_multiplier: float = 2.2,
        head_channels: int | None = None,
        se_ratio: float = 0.25,
        bn_eps: float = BN_EPS_TF,
        bn_momentum: float = 0.1,
        keep_classifier: bool = False,
        num_classes: int = 1000,
        weights: str | None = None,
    ) -> None:
        super().__init__()
        if width_multiplier <= 0 or depth_multiplier <= 0:
            raise ValueError(f"width/depth multipliers must be > 0, got {width_multiplier}, "
                             f"{depth_multiplier}")
        self.stages = scaled_stages(width_multiplier, depth_multiplier)
        stem = round_channels(B0_STEM, width_multiplier)
        head = round_channels(B0_HEAD, width_multiplier) if head_channels is None else head_channels
        if head < 1:
            raise ValueError(f"head_channels must be >= 1, got {head}")
        norm = {"bn_eps": bn_eps, "bn_momentum": bn_momentum}
        self.conv_stem = Conv2dSame(3, stem, 3, stride=2)
        self.bn1 = nn.BatchNorm2d(stem, eps=bn_eps, momentum=bn_momentum)
        self.act1 = nn.SiLU()
        stages: list[nn.Module] = []
        in_ch = stem
        for spec in self.stages:
            blocks: list[nn.Module] = []
            for b in range(spec.repeats):
                stride = spec.stride if b == 0 else 1
                if spec.kind == "ds":
                    blocks.append(DepthwiseSeparable(in_ch, spec.channels, spec.kernel, stride,
                                                     se_ratio, **norm))
                else:
                    blocks.append(InvertedResidual(in_ch, spec.channels, spec.kernel, stride,
                                                   spec.expansion, se_ratio, **norm))
                in_ch = spec.channels
            stages.append(nn.Sequential(*blocks))
        self.blocks = nn.Sequential(*stages)
        self.conv_head = nn.Conv2d(in_ch, head, 1, bias=False)
        # bn2 exists for the weight files' keys; AdaBins' taps never use its output.
        self.bn2 = nn.BatchNorm2d(head, eps=bn_eps, momentum=bn_momentum)
        self.classifier = nn.Linear(head, num_classes) if keep_classifier else None
        self.feature_channels = [self.stages[i].channels for i in TAP_STAGES] + [head]
        self._init_weights()
        if weights is not None:
            self.load_imagenet(weights)

    def _init_weights(self) -> None:
        """gen-efficientnet's rule: conv ``N(0, 2/fan_out)`` with ``fan_out = k*k*out/groups``,
        BN weight 1 / bias 0, linear ``U(-1/sqrt(out), 1/sqrt(out))``, zero biases."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                fan_out = m.kernel_size[0] * m.kernel_size[1] * m.out_channels // m.groups
                nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / fan_out))
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear):
                bound = 1.0 / math.sqrt(m.weight.shape[0])
                nn.init.uniform_(m.weight, -bound, bound)
                nn.init.zeros_(m.bias)

    def load_imagenet(self, source: str | Path) -> None:
        """Strictly load an ImageNet state dict with the public names (see the class doc)."""
        state = load_state_dict_source(source)
        if self.classifier is None:
            state = {k: v for k, v in state.items() if not k.startswith("classifier.")}
        load_matching(self, state, strict=True, what=f"EfficientNet ImageNet weights {source}")

    def forward(self, x: Tensor) -> list[Tensor]:
        """``[B,3,H,W]`` -> 5 feature maps at strides 2, 4, 8, 16, 32 (see the class doc)."""
        if x.dim() != 4 or x.shape[1] != 3:
            raise ValueError(f"EfficientNet expects [B,3,H,W], got {list(x.shape)}")
        out = self.act1(self.bn1(self.conv_stem(x)))
        taps = []
        for index, stage in enumerate(self.blocks):
            out = stage(out)
            if index in TAP_STAGES:
                taps.append(out)
        taps.append(self.conv_head(out))
        return taps


def parameter_count(module: nn.Module, prefixes: Sequence[str] = ("",)) -> int:
    """Number of parameters whose name starts with one of ``prefixes``."""
    return sum(p.numel() for n, p in module.named_parameters() if n.startswith(tuple(prefixes)))
