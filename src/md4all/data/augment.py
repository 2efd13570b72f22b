"""Input augmentations of the depth and pose nets: heavy noise and random erasing (spec §5)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor


class HeavyNoise:
    """Additive per-pixel noise on a share of the inputs (spec §5.3, paper appendix).

    ``gaussian`` (the authors' code, Q3): ``low + (high - low) * N(0, 1)``, i.e. N(0.005, 0.045²);
    ``uniform`` (the paper's text): U[low, high]. The result is clamped to [0, 1]. One pattern
    per frame, shared by the depth and pose inputs of that frame; losses use the clean frames.

    Args:
        probability: share of samples that get noise (the authors: 0.5 on nuScenes).
        distribution: ``gaussian`` or ``uniform``.
        low, high: the distribution's parameters.
        quantize: round to 8-bit levels afterwards, as the authors' PIL round trip does.
    """

    def __init__(self, probability: float = 0.5, distribution: str = "gaussian",
                 low: float = 0.005, high: float = 0.05, quantize: bool = False) -> None:
        if distribution not in ("gaussian", "uniform"):
            raise ValueError(f"noise.distribution must be 'gaussian' or 'uniform', got {distribution!r}")
        self.probability, self.distribution = probability, distribution
        self.low, self.high, self.quantize = low, high, quantize

    def pattern(self, shape: Sequence[int], generator: torch.Generator | None = None) -> Tensor:
        """One noise pattern of ``shape`` (e.g. ``[3,H,W]``)."""
        if self.distribution == "gaussian":
            return self.low + (self.high - self.low) * torch.randn(shape, generator=generator)
        return self.low + (self.high - self.low) * torch.rand(shape, generator=generator)

    def apply(self, image: Tensor, pattern: Tensor) -> Tensor:
        """``clamp(image + pattern, 0, 1)`` (8-bit quantised if configured)."""
        out = (image + pattern).clamp(0.0, 1.0)
        return torch.round(out * 255.0) / 255.0 if self.quantize else out


class RandomErasing:
    """Erase one random rectangle of an input with some probability (degraded translations).

    The paper's degraded-ForkGAN study: 10 % of the inputs, a patch of 5–10 % of the image area
    with aspect ratio 0.3–3.3, filled with ``value``.
    """

    def __init__(self, probability: float = 0.1, scale: Sequence[float] = (0.05, 0.10),
                 ratio: Sequence[float] = (0.3, 3.3), value: float = 0.0) -> None:
        if not (0 < scale[0] <= scale[1] <= 1 and 0 < ratio[0] <= ratio[1]):
            raise ValueError(f"erasing.scale must be in (0, 1] and ordered, erasing.ratio positive "
                             f"and ordered; got scale {list(scale)}, ratio {list(ratio)}")
        self.probability, self.scale, self.ratio, self.value = probability, scale, ratio, value

    def __call__(self, image: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """A copy of ``[C,H,W]`` with one patch erased (or ``image`` itself when not drawn)."""
        if torch.rand((), generator=generator).item() >= self.probability:
            return image
        height, width = image.shape[-2:]
        for _ in range(10):  # rejection sampling of a patch that fits
            u = torch.rand(4, generator=generator).tolist()
            area = height * width * (self.scale[0] + (self.scale[1] - self.scale[0]) * u[0])
            log_ratio = math.log(self.ratio[0]) + (math.log(self.ratio[1]) - math.log(self.ratio[0])) * u[1]
            h = round(math.sqrt(area / math.exp(log_ratio)))
            w = round(math.sqrt(area * math.exp(log_ratio)))
            if 0 < h <= height and 0 < w <= width:
                top, left = int(u[2] * (height - h + 1)), int(u[3] * (width - w + 1))
                out = image.clone()
                out[..., top:top + h, left:left + w] = self.value
                return out
        return image
