"""Image operations with hand-written backward passes: the hot spots of a training step.

PyTorch's CPU kernels for ``reflection_pad2d`` backward and ``avg_pool2d`` backward are slow
next to a copy, and a 3x3 box mean built from them (as SSIM needs, spec §8.2) dominated the
loss. The functions here compute exactly the same values; only their gradients are cheaper.
``tests/unit/test_ops.py`` checks both against PyTorch's own operations in float64.

It also holds :func:`bin_centers`, the AdaBins bin midpoints that the model and the
supervised loss share (so ``losses/`` need not import ``models/``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: The two implementations of the loss's hot spots (SSIM, warping): ``fast``, the hand-fused
#: kernels (this module's box means, hand-written backward passes), and ``reference``, the
#: readable kornia composition they are pinned to by float64 parity tests.
KERNELS = ("fast", "reference")


def check_kernels(kernels: str) -> None:
    """Raise a ValueError unless ``kernels`` is one of :data:`KERNELS`."""
    if kernels not in KERNELS:
        raise ValueError(f"kernels must be one of {KERNELS}, got {kernels!r}")


@functools.cache
def compiled(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``torch.compile(fn, fullgraph=True)``, made once per function (Inductor compiles once
    per input shape): the loss terms' kernels under ``run.compile=true``."""
    return torch.compile(fn, fullgraph=True)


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
    # in the gradient's own memory format: a channels_last network keeps channels_last grads
    return rows[:, :, :, 1:-1].clone(memory_format=torch.preserve_format)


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


class _StemMaxPool(torch.autograd.Function):
    """``F.max_pool2d(x, 3, 2, 1)`` with each pass in the layout where PyTorch's CPU kernel is
    fast: the forward in channels_last (~3x faster than NCHW), the backward in NCHW (~3x faster
    than channels_last). Both kernels pick the first maximum of a window in the same scan order,
    so the indices, and with them the gradients, are those of ``F.max_pool2d``."""

    @staticmethod
    def forward(ctx: Any, x: Tensor) -> Tensor:
        layout = (torch.channels_last if x.is_contiguous(memory_format=torch.channels_last)
                  and not x.is_contiguous() else torch.contiguous_format)
        out, indices = torch.ops.aten.max_pool2d_with_indices(
            x.contiguous(memory_format=torch.channels_last), [3, 3], [2, 2], [1, 1])
        ctx.save_for_backward(indices)
        ctx.input_shape, ctx.layout = x.shape, layout
        return out.contiguous(memory_format=layout)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        (indices,) = ctx.saved_tensors
        # the kernel reads only the input's shape and layout: an NCHW placeholder will do
        placeholder = grad.new_empty(ctx.input_shape)
        grad_input = torch.ops.aten.max_pool2d_with_indices_backward(
            grad.contiguous(), placeholder, [3, 3], [2, 2], [1, 1], [1, 1], False,
            indices.contiguous())
        return grad_input.contiguous(memory_format=ctx.layout)


def stem_max_pool(x: Tensor) -> Tensor:
    """ResNet's stem pooling ``max_pool2d(kernel 3, stride 2, padding 1)``:
    ``[B,C,H,W] -> [B,C,ceil(H/2),ceil(W/2)]``, output in the input's memory format.

    CPU tensors that need a gradient take :class:`_StemMaxPool`, without one the channels_last
    forward; GPUs, tracing, exporting and ``torch.compile`` take PyTorch's own operation.
    """
    if (x.device.type != "cpu" or torch.jit.is_tracing() or torch.compiler.is_compiling()
            or torch.compiler.is_exporting()):
        return F.max_pool2d(x, 3, 2, 1)
    if x.requires_grad and torch.is_grad_enabled():
        return _StemMaxPool.apply(x)
    out = F.max_pool2d(x.contiguous(memory_format=torch.channels_last), 3, 2, 1)
    return out if x.is_contiguous(memory_format=torch.channels_last) else out.contiguous()


class StemMaxPool(nn.Module):
    """Module form of :func:`stem_max_pool` (no parameters, so no state-dict keys)."""

    def forward(self, x: Tensor) -> Tensor:
        return stem_max_pool(x)


def upsample_nearest2x(x: Tensor) -> Tensor:
    """``F.interpolate(x, scale_factor=2, mode="nearest")``: ``[B,C,H,W] -> [B,C,2H,2W]``, in
    the input's memory format.

    Under ``torch.compile`` as a broadcast view: Inductor turns its backward into a sum of 2x2
    blocks, ~10x faster than the scatter it makes of ``upsample_nearest2d``'s backward (the
    decoder's five levels, fwd + bwd: 3.3 vs 38 ms on 2 cores). Eager PyTorch's own kernels are
    the faster ones there (4.6 vs 22 ms), so eager code takes them.
    """
    if not torch.compiler.is_compiling():
        return F.interpolate(x, scale_factor=2, mode="nearest")
    batch, channels, height, width = x.shape
    if x.is_contiguous(memory_format=torch.channels_last):
        pixels = x.permute(0, 2, 3, 1)[:, :, None, :, None, :]  # [B,H,1,W,1,C]
        up = pixels.expand(batch, height, 2, width, 2, channels)
        return up.reshape(batch, 2 * height, 2 * width, channels).permute(0, 3, 1, 2)
    up = x[:, :, :, None, :, None].expand(batch, channels, height, 2, width, 2)
    return up.reshape(batch, channels, 2 * height, 2 * width)


def bin_centers(bin_edges: Tensor) -> Tensor:
    """``[B,n+1]`` bin edges -> ``[B,n]`` midpoints (AdaBins' bin centres)."""
    return 0.5 * (bin_edges[:, :-1] + bin_edges[:, 1:])
