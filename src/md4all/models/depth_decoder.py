"""Monodepth2's multi-scale disparity decoder, with its exact key layout (spec §6.1, §11.1)."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from md4all.ops import ReflectionPad1, upsample_nearest2x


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
            x = upsample_nearest2x(x)
            if i > 0:
                x = torch.cat([x, features[i - 1]], dim=1)
            x = self._upconv(i, 1)(x)
            if i in self.scales:
                outputs.append(torch.sigmoid(self._dispconv(i)(x)))
        return outputs[::-1]


# Nearest 2x upsampling repeats every pixel, so a 3x3 window of the upsampled image covers only
# two low-resolution pixels per axis: output 2j reads x[j-1] (tap 0) and x[j] (taps 1+2), output
# 2j+1 reads x[j] (taps 0+1) and x[j+1] (tap 2). That is a stride-2 transposed convolution with a
# 4-tap kernel per axis on the low-resolution input, of which each output meets 2 per axis (4
# instead of 9 multiply-adds per output pixel and channel pair). A 1-pixel reflection of the upsampled image equals a 1-pixel edge pad of the
# low-resolution one, whose own border pixels then play x[-1] and x[h].
# Row k of this matrix sums the 3x3 taps that the transposed kernel's tap k stands for.
_UPSAMPLED_TAPS = ((0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (1.0, 1.0, 0.0), (1.0, 0.0, 0.0))


def upsampled_conv_kernel(weight: Tensor) -> Tensor:
    """3x3 kernel ``[O,C,3,3]`` applied after a 2x nearest upsampling and a reflection pad ->
    the kernel ``[C,O,4,4]`` of ``conv_transpose2d(stride=2, padding=3)`` on the edge-padded
    low-resolution input that gives the same output (computed in float64)."""
    taps = torch.tensor(_UPSAMPLED_TAPS, dtype=torch.float64, device=weight.device)
    kernel = torch.einsum("pk,ockl,ql->copq", taps, weight.double(), taps)
    return kernel.to(weight.dtype).contiguous()


class UpsampledConvBlock(nn.Module):
    """A :class:`ConvBlock` applied to ``cat(upsample2x(x), skip)`` without upsampling ``x``.

    ``ELU(conv3x3(reflect_pad(cat(nearest_2x(x), skip))))`` becomes ``ELU(transposed_conv(
    edge_pad(x)) + conv3x3(reflect_pad(skip)))``: the same values with 4/9 of the
    multiply-adds on the upsampled channels and no upsampled copy (see
    :func:`upsampled_conv_kernel`). Inference only (the weights are buffers).

    Args:
        block: the ConvBlock whose first ``upsampled_channels`` inputs are the upsampled ones.
        upsampled_channels: channels of ``x``; the rest of the block's inputs are ``skip``.
    """

    def __init__(self, block: ConvBlock, upsampled_channels: int) -> None:
        super().__init__()
        weight, bias = block.conv.conv.weight.detach(), block.conv.conv.bias.detach()
        if not 0 < upsampled_channels <= weight.shape[1]:
            raise ValueError(f"upsampled_channels must be in 1..{weight.shape[1]}, got "
                             f"{upsampled_channels}")
        self.register_buffer("upsampled_weight",
                             upsampled_conv_kernel(weight[:, :upsampled_channels]))
        self.register_buffer("skip_weight", weight[:, upsampled_channels:].clone())
        self.register_buffer("bias", bias.clone())
        self.skip_channels = int(weight.shape[1] - upsampled_channels)

    def forward(self, x: Tensor, skip: Tensor | None = None) -> Tensor:
        """``x [B,C,h,w]``, ``skip [B,S,2h,2w]`` (None when S = 0) -> ``[B,O,2h,2w]``."""
        if (skip is None) != (self.skip_channels == 0):
            raise ValueError(f"this block takes {self.skip_channels} skip channels, got "
                             f"{None if skip is None else list(skip.shape)}")
        edge = F.pad(x, (1, 1, 1, 1), mode="replicate")
        if skip is None:
            out = F.conv_transpose2d(edge, self.upsampled_weight, self.bias, stride=2, padding=3)
        else:
            out = F.conv_transpose2d(edge, self.upsampled_weight, stride=2, padding=3)
            out = F.conv2d(F.pad(skip, (1, 1, 1, 1), mode="reflect"), self.skip_weight,
                           self.bias) + out
        return F.elu(out)


class SingleChannelConv3x3(nn.Module):
    """A one-output :class:`Conv3x3` as a matrix product and nine shifted sums,
    ``[B,C,H,W] -> [B,1,H,W]``: the same values, ~4x faster on the CPU than oneDNN's
    one-output-channel convolution. Inference only (the weights are buffers)."""

    def __init__(self, conv: Conv3x3) -> None:
        super().__init__()
        weight = conv.conv.weight.detach()
        if weight.shape[0] != 1:
            raise ValueError(f"SingleChannelConv3x3 needs a 1-output conv, got {weight.shape[0]}")
        self.register_buffer("taps", weight[0].reshape(weight.shape[1], 9).clone())  # [C,9]
        self.register_buffer("bias", conv.conv.bias.detach().clone())

    def forward(self, x: Tensor) -> Tensor:
        height, width = x.shape[-2:]
        # per pixel its contribution to each of its 9 neighbours [B,9,H,W]; padding these 9
        # channels equals padding the C input channels first (a per-pixel map commutes with it)
        per_tap = (x.permute(0, 2, 3, 1) @ self.taps).permute(0, 3, 1, 2)
        padded = F.pad(per_tap, (1, 1, 1, 1), mode="reflect")
        out = self.bias.view(1, 1, 1)
        for k in range(9):
            dy, dx = divmod(k, 3)
            out = out + padded[:, k, dy:dy + height, dx:dx + width]
        return out.unsqueeze(1)


class FoldedDepthDecoder(nn.Module):
    """A :class:`DepthDecoder`'s scale-0 output, computed faster for deployment.

    The nearest upsampling of each level is folded into the next convolution
    (:class:`UpsampledConvBlock`) and the scale-0 disparity conv runs as a matrix product
    (:class:`SingleChannelConv3x3`); the other scales are not computed. Equal to the decoder up
    to float rounding (float64 parity test). Inference only.
    """

    def __init__(self, decoder: DepthDecoder) -> None:
        super().__init__()
        levels = range(4, -1, -1)
        self.level_convs = nn.ModuleList(copy.deepcopy(decoder._upconv(i, 0)) for i in levels)
        self.upsampled_convs = nn.ModuleList(
            UpsampledConvBlock(decoder._upconv(i, 1), decoder.num_ch_dec[i]) for i in levels)
        self.dispconv = SingleChannelConv3x3(decoder._dispconv(0))
        self.eval()

    def forward(self, features: Sequence[Tensor]) -> list[Tensor]:
        """5 features ``[B,C_i,H/2^(i+1),W/2^(i+1)]`` -> ``[sigmoid disparity [B,1,H,W]]``."""
        if len(features) != 5:
            raise ValueError(f"FoldedDepthDecoder expects 5 encoder features, got {len(features)}")
        x = features[4]
        for i, level_conv, upsampled_conv in zip(range(4, -1, -1), self.level_convs,
                                                 self.upsampled_convs, strict=True):
            x = upsampled_conv(level_conv(x), features[i - 1] if i > 0 else None)
        return [torch.sigmoid(self.dispconv(x))]
