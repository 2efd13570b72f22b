"""Photometric reconstruction error: SSIM + L1 and the per-pixel minimum (spec §8.2).

The maths is Monodepth2's, as used by md4all: SSIM over a 3x3 box window with reflection
padding (kornia's ``ssim`` uses a Gaussian window, so it is built here from ``box_blur``), the
distance ``clamp((1 - SSIM) / 2, 0, 1)`` and ``alpha * SSIM + (1 - alpha) * L1``, both averaged
over channels.
"""

from __future__ import annotations

import torch
from kornia.filters import box_blur
from torch import Tensor


def _local_mean(x: Tensor) -> Tensor:
    """3x3 box mean with reflection padding, ``[B,C,H,W] -> [B,C,H,W]``."""
    return box_blur(x, 3, border_type="reflect")


def ssim(x: Tensor, y: Tensor, c1: float = 0.01**2, c2: float = 0.03**2) -> Tensor:
    """Per-pixel SSIM distance ``clamp((1 - SSIM(x, y)) / 2, 0, 1)``.

    Args:
        x: ``[B,C,H,W]`` image (H, W >= 2 for the reflection padding).
        y: ``[B,C,H,W]`` image.
        c1: luminance stabiliser (``(0.01 L)^2`` with dynamic range ``L = 1``).
        c2: contrast stabiliser (``(0.03 L)^2``).

    Returns:
        ``[B,C,H,W]`` distance in ``[0, 1]``; 0 where the images agree.
    """
    if x.dim() != 4 or x.shape != y.shape:
        raise ValueError(
            f"ssim needs two [B,C,H,W] tensors of one shape, got "
            f"{list(x.shape)} and {list(y.shape)}"
        )
    # One blur over the five stacked maps: the hot path of every training step.
    mu_x, mu_y, mean_xx, mean_yy, mean_xy = _local_mean(
        torch.cat([x, y, x * x, y * y, x * y], dim=1)
    ).chunk(5, dim=1)
    sigma_x = mean_xx - mu_x * mu_x
    sigma_y = mean_yy - mu_y * mu_y
    sigma_xy = mean_xy - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    denominator = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + sigma_y + c2)
    return torch.clamp((1 - numerator / denominator) / 2, 0, 1)


def photometric_error(pred: Tensor, target: Tensor, alpha: float = 0.85) -> Tensor:
    """Per-pixel error ``alpha * mean_c(ssim) + (1 - alpha) * mean_c(|pred - target|)``.

    Args:
        pred: ``[B,C,H,W]`` synthesised (or unwarped) image.
        target: ``[B,C,H,W]`` key image.
        alpha: weight of the SSIM term (0.85 in the authors' code).

    Returns:
        ``[B,1,H,W]`` error map.
    """
    l1 = (pred - target).abs().mean(dim=1, keepdim=True)
    ssim_term = ssim(pred, target).mean(dim=1, keepdim=True)
    return alpha * ssim_term + (1 - alpha) * l1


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
