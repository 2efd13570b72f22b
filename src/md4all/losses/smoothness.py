"""Edge-aware disparity smoothness on mean-normalised disparity (spec §8.3)."""

from __future__ import annotations

import torch
from torch import Tensor


def _grad_x(t: Tensor) -> Tensor:
    """Forward difference along width, ``t[..., :-1] - t[..., 1:]`` -> ``[B,C,H,W-1]``."""
    return t[:, :, :, :-1] - t[:, :, :, 1:]


def _grad_y(t: Tensor) -> Tensor:
    """Forward difference along height, ``t[..., :-1, :] - t[..., 1:, :]`` -> ``[B,C,H-1,W]``."""
    return t[:, :, :-1, :] - t[:, :, 1:, :]


def normalize_disparity(disp: Tensor, min_mean: float = 1e-6) -> Tensor:
    """Divide each disparity map by its spatial mean (clamped to ``>= min_mean``), ``[B,1,H,W]``."""
    mean = disp.mean(dim=(2, 3), keepdim=True).clamp(min=min_mean)
    return disp / mean


def edge_aware_smoothness(disp: Tensor, image: Tensor) -> Tensor:
    """Edge-aware smoothness ``mean|dx d*| e^{-mean_c|dx I|} + mean|dy d*| e^{-mean_c|dy I|}``.

    ``d* = disp / mean_HW(disp)`` makes the term invariant to the scale of the disparity. This
    is one scale's term only: the caller applies the per-scale weight (``1/2^s`` in the
    authors' code, spec Q11), the average over scales and the loss weight.

    Args:
        disp: ``[B,1,H,W]`` disparity (H, W >= 2).
        image: ``[B,C,H,W]`` image at the same resolution, in ``[0, 1]``.

    Returns:
        scalar tensor.
    """
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp must be [B,1,H,W], got {list(disp.shape)}")
    if image.dim() != 4 or image.shape[0] != disp.shape[0] or image.shape[-2:] != disp.shape[-2:]:
        raise ValueError(
            f"image must be [B,C,H,W] matching disp {list(disp.shape)}, got {list(image.shape)}"
        )
    norm_disp = normalize_disparity(disp)
    weight_x = torch.exp(-_grad_x(image).abs().mean(dim=1, keepdim=True))
    weight_y = torch.exp(-_grad_y(image).abs().mean(dim=1, keepdim=True))
    smooth_x = _grad_x(norm_disp).abs() * weight_x
    smooth_y = _grad_y(norm_disp).abs() * weight_y
    return smooth_x.mean() + smooth_y.mean()
