"""Photometric reconstruction error: SSIM + L1 and the per-pixel minimum (spec §8.2).

The maths is Monodepth2's, as used by md4all: SSIM over a 3x3 box window with reflection
padding, the distance ``clamp((1 - SSIM) / 2, 0, 1)`` and ``alpha * SSIM + (1 - alpha) * L1``,
both averaged over channels.

Two implementations compute it (``kernels``, see :data:`md4all.ops.KERNELS`). The reference,
:func:`ssim_reference`, is the maths as written: window means from
``kornia.filters.box_blur(..., border_type="reflect")`` (kornia's own ``ssim`` uses a Gaussian
window) and plain autograd. The fast path, the default, computes the same values on the kernels
below; the float64 parity tests pin it to the reference.

Every training step compares one key image with many others (each reference frame warped at
every scale, and unwarped), so the key's window statistics are computed once
(:func:`key_statistics`) and the comparison runs through an autograd function with a
hand-written backward pass (:class:`_SSIMToKey`): same values, a fraction of the work.
With ``compiled=True`` (what ``run.compile=true`` turns on) :func:`photometric_error`
against a key goes one step further (:class:`_PhotometricToKey`): SSIM and L1 in one function
whose element-wise stages run as ``torch.compile``-d (Inductor) loops; it stores only the three
box-mean maps and recomputes SSIM's factors from them in the backward: ~2x less time per
comparison on the CPU, the same values up to float rounding (tested in float64).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from kornia.filters import box_blur
from torch import Tensor

from md4all.ops import box_mean, box_mean_adjoint, check_kernels, compiled

C1 = 0.01**2
C2 = 0.03**2


class KeyStatistics(NamedTuple):
    """A key image and its SSIM window statistics, shared by every comparison with it.

    Fields are ``[B,C,H,W]``: the image ``y``, its local mean ``mu_y``, ``mu_y^2`` and the local
    variance ``sigma_y^2``; ``c1``/``c2`` are the stabilisers of the comparisons.
    """

    image: Tensor
    mean: Tensor
    mean_sq: Tensor
    var: Tensor
    c1: float
    c2: float


def key_statistics(y: Tensor, c1: float = C1, c2: float = C2) -> KeyStatistics:
    """Window statistics of a key image ``y`` ``[B,C,H,W]`` that receives no gradient."""
    if y.dim() != 4 or min(y.shape[-2:]) < 2:
        raise ValueError(f"the key image must be [B,C,H,W] with H, W >= 2, got {list(y.shape)}")
    if y.requires_grad:
        raise ValueError("key_statistics is for a key image without gradient; use ssim(x, y)")
    mu_y, mean_yy = box_mean(torch.cat([y, y * y], dim=1)).chunk(2, dim=1)
    sq = mu_y * mu_y
    return KeyStatistics(y, mu_y, sq, mean_yy - sq, c1, c2)


def ssim_reference(x: Tensor, y: Tensor, c1: float = C1, c2: float = C2) -> Tensor:
    """SSIM distance ``clamp((1 - SSIM(x, y)) / 2, 0, 1)`` ``[B,C,H,W]`` of two ``[B,C,H,W]``
    images (H, W >= 2), by plain autograd through kornia's reflect-padded 3x3 box blur
    (gradients for ``x`` and ``y``): the reference the fast :func:`ssim` is tested against.

    Example:
        >>> x = torch.full((1, 1, 3, 3), 0.5)
        >>> ssim_reference(x, x).abs().max().item()
        0.0
    """
    if x.dim() != 4 or x.shape != y.shape or min(x.shape[-2:]) < 2:
        raise ValueError(f"ssim_reference needs two [B,C,H,W] tensors of one shape with "
                         f"H, W >= 2, got {list(x.shape)} and {list(y.shape)}")
    mu_x, mu_y, mean_xx, mean_yy, mean_xy = box_blur(
        torch.cat([x, y, x * x, y * y, x * y], dim=1), 3, border_type="reflect"
    ).chunk(5, dim=1)
    sigma_x = mean_xx - mu_x * mu_x
    sigma_y = mean_yy - mu_y * mu_y
    sigma_xy = mean_xy - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    denominator = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + sigma_y + c2)
    return torch.clamp((1 - numerator / denominator) / 2, 0, 1)


def _window_terms(mu_x: Tensor, m_xx: Tensor, m_xy: Tensor, mu_y: Tensor, mean_sq: Tensor,
                  var: Tensor, c1: float, c2: float) -> tuple[Tensor, ...]:
    """SSIM's factors from the box means of ``x`` (``mu_x``, ``m_xx``, ``m_xy``) and the key's
    statistics: ``(a1, a2, b1, b2, s, raw)`` with ``s = a1 a2 / (b1 b2)``, ``raw = (1 - s) / 2``.
    """
    mu_xy = mu_x * mu_y
    sq_x = mu_x * mu_x
    a1 = 2 * mu_xy + c1
    a2 = 2 * (m_xy - mu_xy) + c2
    # Summed in this order, x == y gives A1 == B1 and A2 == B2 exactly (distance 0).
    b1 = (sq_x + mean_sq) + c1
    b2 = ((m_xx - sq_x) + var) + c2
    s = a1 * a2 / (b1 * b2)
    return a1, a2, b1, b2, s, (1 - s) / 2


def _window_grads(g_s: Tensor, mu_x: Tensor, mu_y: Tensor, a1: Tensor, a2: Tensor, b1: Tensor,
                  b2: Tensor, s: Tensor) -> Tensor:
    """Gradients of the three box-mean maps ``(mu_x, m_xx, m_xy)`` from the gradient ``g_s`` of
    ``s``, concatenated ``[B,3C,H,W]`` for one adjoint box mean."""
    q = g_s / (b1 * b2)
    g_a1, g_a2 = q * a2, q * a1
    g_b1, g_b2 = -g_s * s / b1, -g_s * s / b2
    g_mu_x = 2 * mu_y * (g_a1 - g_a2) + 2 * mu_x * (g_b1 - g_b2)
    return torch.cat([g_mu_x, g_b2, 2 * g_a2], dim=1)


class _SSIMToKey(torch.autograd.Function):
    """SSIM distance of ``x`` to a fixed key, with its gradient for ``x`` written out.

    With ``S = A1 A2 / (B1 B2)``, ``A1 = 2 mu_x mu_y + c1``, ``A2 = 2 (m_xy - mu_x mu_y) + c2``,
    ``B1 = mu_x^2 + mu_y^2 + c1``, ``B2 = m_xx - mu_x^2 + sigma_y^2 + c2`` (``m`` are box
    means), the chain rule gives the gradients of the three box-mean maps ``mu_x``, ``m_xx``,
    ``m_xy``; one adjoint box mean carries them back to ``x``.
    """

    @staticmethod
    def forward(ctx: Any, x: Tensor, key: KeyStatistics) -> Tensor:
        y, mu_y = key.image, key.mean
        mu_x, m_xx, m_xy = box_mean(torch.cat([x, x * x, x * y], dim=1)).chunk(3, dim=1)
        a1, a2, b1, b2, s, raw = _window_terms(mu_x, m_xx, m_xy, mu_y, key.mean_sq, key.var,
                                               key.c1, key.c2)
        ctx.save_for_backward(x, y, mu_x, mu_y, a1, a2, b1, b2, s, raw)
        return raw.clamp(0, 1)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, None]:
        x, y, mu_x, mu_y, a1, a2, b1, b2, s, raw = ctx.saved_tensors
        # clamp passes the gradient where min <= raw <= max, as torch.clamp does.
        g_s = grad * ((raw >= 0) & (raw <= 1)) * -0.5
        back_mu, back_xx, back_xy = box_mean_adjoint(
            _window_grads(g_s, mu_x, mu_y, a1, a2, b1, b2, s)).chunk(3, dim=1)
        return back_mu + 2 * x * back_xx + y * back_xy, None


def _photometric_forward(x: Tensor, y: Tensor, mu_y: Tensor, mean_sq: Tensor, var: Tensor,
                         alpha: float, c1: float, c2: float) -> tuple[Tensor, ...]:
    """``alpha * mean_c(SSIM distance) + (1 - alpha) * mean_c|x - y|`` ``[B,1,H,W]`` and the box
    means ``mu_x, m_xx, m_xy`` ``[B,C,H,W]`` the backward needs."""
    mu_x, m_xx, m_xy = box_mean(torch.cat([x, x * x, x * y], dim=1)).chunk(3, dim=1)
    raw = _window_terms(mu_x, m_xx, m_xy, mu_y, mean_sq, var, c1, c2)[-1]
    ssim_term = raw.clamp(0, 1).mean(dim=1, keepdim=True)
    l1 = (x - y).abs().mean(dim=1, keepdim=True)
    return alpha * ssim_term + (1 - alpha) * l1, mu_x, m_xx, m_xy


def _photometric_backward_pointwise(grad: Tensor, x: Tensor, y: Tensor, mu_y: Tensor,
                                    mean_sq: Tensor, var: Tensor, mu_x: Tensor, m_xx: Tensor,
                                    m_xy: Tensor, alpha: float, c1: float, c2: float
                                    ) -> tuple[Tensor, Tensor]:
    """From ``grad`` ``[B,1,H,W]``: the box-mean maps' gradients ``[B,3C,H,W]`` (SSIM part) and
    the L1 part's gradient for ``x`` ``[B,C,H,W]``."""
    channels = x.shape[1]
    a1, a2, b1, b2, s, raw = _window_terms(mu_x, m_xx, m_xy, mu_y, mean_sq, var, c1, c2)
    g_s = grad * ((raw >= 0) & (raw <= 1)) * (-0.5 * alpha / channels)
    g_l1 = grad * torch.sign(x - y) * ((1 - alpha) / channels)
    return _window_grads(g_s, mu_x, mu_y, a1, a2, b1, b2, s), g_l1


def _photometric_backward_combine(back: Tensor, x: Tensor, y: Tensor, g_l1: Tensor) -> Tensor:
    """The gradient for ``x`` from the adjoint box means ``back`` ``[B,3C,H,W]`` and ``g_l1``."""
    back_mu, back_xx, back_xy = back.chunk(3, dim=1)
    return back_mu + 2 * x * back_xx + y * back_xy + g_l1


class _PhotometricToKey(torch.autograd.Function):
    """:func:`photometric_error` of ``x`` to a fixed key on compiled kernels, with its gradient
    for ``x`` written out (the SSIM part as in :class:`_SSIMToKey`, the L1 part
    ``sign(x - y)``). The adjoint box mean stays eager: PyTorch's slices beat Inductor's
    stencil loop there."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, key: KeyStatistics, alpha: float) -> Tensor:
        error, mu_x, m_xx, m_xy = compiled(_photometric_forward)(
            x, key.image, key.mean, key.mean_sq, key.var, alpha, key.c1, key.c2)
        ctx.save_for_backward(x, key.image, key.mean, key.mean_sq, key.var, mu_x, m_xx, m_xy)
        ctx.constants = (alpha, key.c1, key.c2)
        return error

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, None, None]:
        x, y, *rest = ctx.saved_tensors
        window_grads, g_l1 = compiled(_photometric_backward_pointwise)(
            grad.contiguous(), x, y, *rest, *ctx.constants)
        back = box_mean_adjoint(window_grads)
        return compiled(_photometric_backward_combine)(back, x, y, g_l1), None, None


def ssim(x: Tensor, y: Tensor | KeyStatistics, c1: float = C1, c2: float = C2) -> Tensor:
    """Per-pixel SSIM distance ``clamp((1 - SSIM(x, y)) / 2, 0, 1)``.

    Args:
        x: ``[B,C,H,W]`` image (H, W >= 2 for the reflection padding).
        y: ``[B,C,H,W]`` image, or a key's :class:`KeyStatistics` (then ``c1``/``c2`` are the
            key's). A ``y`` that needs a gradient takes the plain autograd path.
        c1: luminance stabiliser (``(0.01 L)^2`` with dynamic range ``L = 1``).
        c2: contrast stabiliser (``(0.03 L)^2``).

    Returns:
        ``[B,C,H,W]`` distance in ``[0, 1]``; 0 where the images agree.
    """
    target = y.image if isinstance(y, KeyStatistics) else y
    if x.dim() != 4 or x.shape != target.shape:
        raise ValueError(
            f"ssim needs two [B,C,H,W] tensors of one shape, got "
            f"{list(x.shape)} and {list(target.shape)}"
        )
    if isinstance(y, KeyStatistics):
        return _SSIMToKey.apply(x, y)
    if y.requires_grad:
        return ssim_reference(x, y, c1, c2)
    return _SSIMToKey.apply(x, key_statistics(y, c1, c2))


def photometric_error(pred: Tensor, target: Tensor | KeyStatistics, alpha: float = 0.85,
                      compiled: bool = False, kernels: str = "fast") -> Tensor:
    """Per-pixel error ``alpha * mean_c(ssim) + (1 - alpha) * mean_c(|pred - target|)``.

    Args:
        pred: ``[B,C,H,W]`` synthesised (or unwarped) image.
        target: ``[B,C,H,W]`` key image, or its :class:`KeyStatistics` when it is compared
            with many images.
        alpha: weight of the SSIM term (0.85 in the authors' code).
        compiled: against :class:`KeyStatistics`, compute on ``torch.compile``-d kernels
            (:class:`_PhotometricToKey`; needs a C++ compiler, the first call per shape
            compiles for a few seconds). Fast kernels only.
        kernels: ``"fast"`` (the kernels above) or ``"reference"`` (:func:`ssim_reference`,
            plain autograd; the key's statistics are not reused).

    Returns:
        ``[B,1,H,W]`` error map.
    """
    check_kernels(kernels)
    image = target.image if isinstance(target, KeyStatistics) else target
    if compiled and kernels == "fast" and isinstance(target, KeyStatistics):
        if pred.dim() != 4 or pred.shape != image.shape:
            raise ValueError(f"photometric_error needs pred of the key's shape "
                             f"{list(image.shape)}, got {list(pred.shape)}")
        return _PhotometricToKey.apply(pred, target, float(alpha))
    if kernels == "reference":
        c1, c2 = (target.c1, target.c2) if isinstance(target, KeyStatistics) else (C1, C2)
        distance = ssim_reference(pred, image, c1, c2)
    else:
        distance = ssim(pred, target)
    l1 = (pred - image).abs().mean(dim=1, keepdim=True)
    return alpha * distance.mean(dim=1, keepdim=True) + (1 - alpha) * l1


def min_reprojection(errors: list[Tensor]) -> tuple[Tensor, Tensor]:
    """Per-pixel minimum over error maps, Monodepth2's ``min`` reduction (auto-masking by inclusion).

    Args:
        errors: non-empty list of ``[B,1,H,W]`` error maps.

    Returns:
        ``([B,1,H,W] minimum, [B,1,H,W] int64 index of the winning map)``; on ties the first map
        in list order wins.
    """
    if not errors:
        raise ValueError("min_reprojection needs at least one error map")
    stacked = torch.cat(errors, dim=1)
    minimum, index = torch.min(stacked, dim=1, keepdim=True)
    return minimum, index
