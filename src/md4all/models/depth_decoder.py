"""Monodepth2's multi-scale disparity decoder, with its exact key layout (spec §6.1, §11.1)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from md4all.ops import ReflectionPad1


class Conv3x3(nn.Module):
    """Reflection-padded 3x3 convolution with bias; ``[B,C,H,W] -> [B,O,H,W]``."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.pad = ReflectionPad1()
        self.conv = nn.Conv2d(in_ch, out_ch, 3)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    """``Conv3x3`` followed by ELU; parameters are named ``conv.conv.{weight,bias}``."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.conv = Conv3x3(in_ch, out_ch)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.nonlin(self.conv(x))


class DepthDecoder(nn.Module):
    """U-Net decoder from 5 encoder features to sigmoid disparities at several scales.

    ``decoder`` is a ModuleList in Monodepth2's order: for i = 4..0 ``upconv(i,0)``,
    ``upconv(i,1)`` (indices 0..9), then ``dispconv(s)`` for each scale (10..), so a state dict
    matches Monodepth2's ``depth.pth`` under the prefix ``decoder.``.

    Args:
        num_ch_enc: channels of the 5 encoder features (strides 2..32).
        num_ch_dec: decoder channels at the 5 levels.
        scales: output scales; must be ``0, 1, ..., k-1`` (k <= 5).
        disp_bias_init: if given, the bias of every dispconv (e.g. -4.6 makes the initial sigmoid
            ~0.01); None keeps PyTorch's default init.
    """

    def __init__(
        self,
        num_ch_enc: Sequence[int],
        num_ch_dec: Sequence[int] = (16, 32, 64, 128, 256),
        scales: Sequence[int] = (0, 1, 2, 3),
        disp_bias_init: float | None = None,
    ) -> None:
        super().__init__()
        self.num_ch_enc = [int(c) for c in num_ch_enc]
        self.num_ch_dec = [int(c) for c in num_ch_dec]
        self.scales = [int(s) for s in scales]
        if len(self.num_ch_enc) != 5 or len(self.num_ch_dec) != 5:
            raise ValueError(
                f"num_ch_enc and num_ch_dec need 5 entries, got {self.num_ch_enc} and "
                f"{self.num_ch_dec}"
            )
        if not 0 < len(self.scales) <= 5 or self.scales != list(range(len(self.scales))):
            raise ValueError(f"scales must be 0, 1, ..., k-1 with k <= 5, got {self.scales}")
        layers: list[nn.Module] = []
        for i in range(4, -1, -1):
            in_ch = self.num_ch_enc[-1] if i == 4 else self.num_ch_dec[i + 1]
            skip = self.num_ch_enc[i - 1] if i > 0 else 0
            layers.append(ConvBlock(in_ch, self.num_ch_dec[i]))
            layers.append(ConvBlock(self.num_ch_dec[i] + skip, self.num_ch_dec[i]))
        layers.extend(Conv3x3(self.num_ch_dec[s], 1) for s in self.scales)
        self.decoder = nn.ModuleList(layers)
        if disp_bias_init is not None:
            for s in self.scales:
                nn.init.constant_(self._dispconv(s).conv.bias, float(disp_bias_init))

    def _upconv(self, i: int, j: int) -> nn.Module:
        """``upconv(i, j)`` of Monodepth2, level i in 0..4, j in {0, 1}."""
        return self.decoder[2 * (4 - i) + j]

    def _dispconv(self, s: int) -> Conv3x3:
        return self.decoder[10 + s]

    def forward(self, features: Sequence[Tensor]) -> list[Tensor]:
        """5 features ``[B,C_i,H/2^(i+1),W/2^(i+1)]`` -> per scale s ``[B,1,H/2^s,W/2^s]``.

        Outputs are sigmoids in (0, 1), listed by scale (index = s).
        """
        if len(features) != 5:
            raise ValueError(f"DepthDecoder expects 5 encoder features, got {len(features)}")
        outputs: list[Tensor] = []
        x = features[4]
        for i in range(4, -1, -1):
            x = self._upconv(i, 0)(x)
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], dim=1)
            x = self._upconv(i, 1)(x)
            if i in self.scales:
                outputs.append(torch.sigmoid(self._dispconv(i)(x)))
        return outputs[::-1]
