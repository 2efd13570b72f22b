"""Image operations with hand-written backward passes: the hot spots of a training step.

PyTorch's CPU kernels for ``reflection_pad2d`` backward and ``avg_pool2d`` backward are slow
next to a copy, and a 3x3 box mean built from them (as SSIM needs, spec §8.2) dominated the
loss. The functions here compute exactly the same values; only their gradients are cheaper.
``tests/test_ops.py`` checks both against PyTorch's own operations in float64.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def fold_reflection(grad_padded: Tensor) -> Tensor:
    """Adjoint of a 1-pixel reflection pad: ``[B,C,H+2,W+2] -> [B,C,H,W]``.

    Padded row 0 is a copy of input row 1 and padded row ``H+1`` a copy of row ``H-2`` (columns
    alike), so their gradients are added back there. Rows are folded over the full padded width
    first, which also carries the corners to their source pixels.
    """
    rows = grad_padded[:, :, 1:-1].clone()  # row r is input row r; columns still padded
    rows[:, :, 1] += grad_padded[:, :, 0]
    rows[:, :, -2] += grad_padded[:, :, -1]
    rows[:, :, :, 2] += rows[:, :, :, 0]  # padded column 2 is input column 1
    rows[:, :, :, -3] += rows[:, :, :, -1]
    return rows[:, :, :, 1:-1].contiguous()


class _ReflectionPad1(torch.autograd.Function):
    """``F.pad(x, (1, 1, 1, 1), mode="reflect")`` with a copy-based backward."""

    @staticmethod
    def forward(ctx: Any, x: Tensor) -> Tensor:
        return F.pad(x, (1, 1, 1, 1), mode="reflect")

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        return fold_reflection(grad)


def reflection_pad1(x: Tensor) -> Tensor:
    """Pad ``[B,C,H,W]`` by one reflected pixel on each side -> ``[B,C,H+2,W+2]`` (H, W >= 2)."""
    if x.dim() != 4 or min(x.shape[-2:]) < 2:
        raise ValueError(f"reflection_pad1 needs [B,C,H,W] with H, W >= 2, got {list(x.shape)}")
    return _ReflectionPad1.apply(x)


class ReflectionPad1(nn.Module):
    """Module form of :func:`reflection_pad1` (no parameters, so no state-dict keys)."""

    def forward(self, x: Tensor) -> Tensor:
        return reflection_pad1(x)


def _box_mean_valid(padded: Tensor) -> Tensor:
    """Mean of every 3x3 window that fits: ``[B,C,H+2,W+2] -> [B,C,H,W]``.

    Two separable passes of shifted-slice additions: on the CPU several times faster than
    ``F.avg_pool2d`` or a depthwise convolution, and the same sums.
    """
    rows = padded[:, :, :-2] + padded[:, :, 1:-1]
    rows += padded[:, :, 2:]
    out = rows[:, :, :, :-2] + rows[:, :, :, 1:-1]
    out += rows[:, :, :, 2:]
    return out.mul_(1 / 9)


def box_mean(x: Tensor) -> Tensor:
    """3x3 box mean with reflection padding, ``[B,C,H,W] -> [B,C,H,W]`` (H, W >= 2).

    The values of ``kornia.filters.box_blur(x, 3, border_type="reflect")``. Differentiable
    through autograd; the SSIM backward in :mod:`md4all.losses.photometric` uses the cheaper
    :func:`box_mean_adjoint` instead.
    """
    return _box_mean_valid(F.pad(x, (1, 1, 1, 1), mode="reflect"))


def box_mean_adjoint(grad: Tensor) -> Tensor:
    """Adjoint (vector-Jacobian product) of :func:`box_mean`, ``[B,C,H,W] -> [B,C,H,W]``.

    The box mean's transpose spreads each gradient over the 3x3 window of the padded image
    (a zero-padded box mean of size ``[H+2,W+2]``); the reflection is then folded back.
    """
    return fold_reflection(_box_mean_valid(F.pad(grad, (2, 2, 2, 2))))
