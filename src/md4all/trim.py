"""Convolutions trimmed to the kernel taps that can meet their input at one input size.

A 3x3 convolution with zero padding 1 on a 1x1 feature map only ever multiplies its centre tap:
the other eight fall on the padding. The pose net sees quarter-size frames in
:class:`md4all.temporal.FrozenPose` (32x16 at the synthetic world's 128x64), where ResNet-18's
``layer4`` (8.4 M of its 11.2 M weights) and the pose decoder run on 1x1 maps; at that size the
net is memory-bound (every weight comes from DRAM on every call). :func:`trim_padding_taps`
returns a copy whose convolutions keep only the kernel rows and columns that touch the input:
the same outputs (the dropped terms are zero times a weight), a fraction of the weights.

    >>> import torch
    >>> conv = torch.nn.Conv2d(4, 8, 3, padding=1)
    >>> x = torch.rand(1, 4, 1, 1)
    >>> trimmed = trim_padding_taps(conv, x)
    >>> trimmed.kernel_size, trimmed.padding
    ((1, 1), (0, 0))
    >>> torch.allclose(trimmed(x), conv(x), atol=1e-6)
    True
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from torch import nn


def used_taps(size: int, kernel: int, stride: int, padding: int) -> tuple[int, int]:
    """The first and last kernel tap (along one axis) that meets the input, ``(first, last)``.

    Args:
        size: the input's length along the axis.
        kernel, stride, padding: the convolution's, along the axis (dilation 1, zero padding).

    Tap ``r`` of output ``i`` reads input ``i * stride - padding + r``.

    >>> used_taps(1, 3, 1, 1), used_taps(2, 3, 2, 1), used_taps(8, 3, 1, 1)
    ((1, 1), (1, 2), (0, 2))
    """
    outputs = (size + 2 * padding - kernel) // stride + 1
    used = [r for r in range(kernel)
            if any(0 <= i * stride - padding + r < size for i in range(outputs))]
    if not used:
        raise ValueError(f"no tap of a kernel {kernel} (stride {stride}, padding {padding}) "
                         f"meets an input of {size}")
    return used[0], used[-1]


def _trimmed_axis(size: int, kernel: int, stride: int, padding: int) -> tuple[int, int, int]:
    """``(first tap, kernel, padding)`` along one axis: trimmed where a symmetric padding keeps
    the output length, else the axis unchanged."""
    first, last = used_taps(size, kernel, stride, padding)
    new_kernel, new_padding = last - first + 1, padding - first
    outputs = (size + 2 * padding - kernel) // stride + 1
    if new_padding >= 0 and (size + 2 * new_padding - new_kernel) // stride + 1 == outputs:
        return first, new_kernel, new_padding
    return 0, kernel, padding


def _trimmable(conv: nn.Conv2d) -> bool:
    """Zero padding given as numbers, no dilation: the taps meet the input as computed."""
    return (conv.padding_mode == "zeros" and not isinstance(conv.padding, str)
            and tuple(conv.dilation) == (1, 1))


def _trim(conv: nn.Conv2d, size: tuple[int, int]) -> nn.Conv2d:
    """``conv`` with only the taps that meet an input of ``size`` (H, W), or ``conv`` itself."""
    (top, kh, ph), (left, kw, pw) = (
        _trimmed_axis(n, k, s, p) for n, k, s, p in
        zip(size, conv.kernel_size, conv.stride, conv.padding, strict=True))
    if (kh, kw) == tuple(conv.kernel_size):
        return conv
    trimmed = nn.Conv2d(conv.in_channels, conv.out_channels, (kh, kw), stride=conv.stride,
                        padding=(ph, pw), groups=conv.groups, bias=conv.bias is not None,
                        device=conv.weight.device, dtype=conv.weight.dtype)
    layout = (torch.channels_last if conv.weight.is_contiguous(memory_format=torch.channels_last)
              and not conv.weight.is_contiguous() else torch.contiguous_format)
    with torch.no_grad():
        weight = conv.weight[:, :, top:top + kh, left:left + kw]
        trimmed.weight.copy_(weight)
        trimmed.weight.data = trimmed.weight.data.contiguous(memory_format=layout)
        if conv.bias is not None:
            trimmed.bias.copy_(conv.bias)
    return trimmed.train(conv.training)


def trim_padding_taps(module: nn.Module, *inputs: Any) -> nn.Module:
    """A copy of ``module`` with every ``nn.Conv2d`` trimmed to the taps that meet its input
    when ``module(*inputs)`` runs (the same outputs at that input size; another size may not
    run). A convolution run at two sizes, or with non-zero padding or dilation, is kept whole.

    Args:
        module: any module; it is not changed.
        inputs: the arguments of one forward call at the size it will run at.
    """
    module = copy.deepcopy(module)
    sizes: dict[str, set[tuple[int, int]]] = {}
    hooks = []
    for name, child in module.named_modules():
        if isinstance(child, nn.Conv2d) and _trimmable(child):
            def record(_: nn.Module, args: tuple, name: str = name) -> None:
                sizes.setdefault(name, set()).add(tuple(args[0].shape[-2:]))
            hooks.append(child.register_forward_pre_hook(record))
    try:
        with torch.no_grad():
            module(*inputs)
    finally:
        for hook in hooks:
            hook.remove()
    for name, seen in sizes.items():
        if len(seen) != 1:
            continue
        trimmed = _trim(module.get_submodule(name), next(iter(seen)))
        if not name:
            return trimmed  # the module is itself one convolution
        parent_name, _, attribute = name.rpartition(".")
        setattr(module.get_submodule(parent_name), attribute, trimmed)
    return module
