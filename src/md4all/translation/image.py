"""Image-space day -> night and day -> rain translators: quick, GAN-free translations.

The synthetic world's own translations re-render the scene geometry with other light models
(``data/synthetic/render.py``); they need the geometry and cannot be applied to a photograph.
These translators work on any image and reuse the world's image-space effects (blur, bloom,
smeared droplets, rain streaks). They are crude, a first run's stand-in for a trained GAN (the
architecture note measured a darken-and-noise night as too far from real night to help
distillation); ``translator=image_night`` / ``translator=image_rain`` select them.

- :class:`ImageNight`: linearise (gamma), expose down, cool tint, darker sky rows, a headlight
  pool in the lower centre, bloom of the bright parts, blur, shot/read noise, gamma back.
- :class:`ImageRain`: desaturate, flatten contrast, darken, haze, a blurred mirror of the scene
  below the horizon (wet road), blur, smeared droplets and streaks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from md4all.data.synthetic.image_effects import bloom, blur, rain_streaks, smear_droplets
from md4all.translation.translators import Translator

_LUMA = (0.299, 0.587, 0.114)


def _generators(seeds: Sequence[int] | None, n: int) -> list[torch.Generator]:
    if seeds is None:
        seeds = torch.randint(0, 2**62, (n,)).tolist()
    if len(seeds) != n:
        raise ValueError(f"{len(seeds)} seeds for a batch of {n} images")
    return [torch.Generator().manual_seed(int(s)) for s in seeds]


def _rows(height: int) -> Tensor:
    """``[1,H,1]`` row coordinate in [0, 1] (0 = top)."""
    return torch.linspace(0.0, 1.0, height).view(1, height, 1)


class _ImageTranslator(Translator):
    """Applies :meth:`one` to every image of the batch on the CPU."""

    def one(self, image: Tensor, generator: torch.Generator) -> Tensor:
        raise NotImplementedError

    @torch.no_grad()
    def translate(self, images: Tensor, seeds: Sequence[int] | None = None) -> Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"expected [B,3,H,W] images, got {tuple(images.shape)}")
        cpu = images.detach().to("cpu", torch.float32)
        out = [self.one(img, g).clamp(0.0, 1.0) for img, g in
               zip(cpu, _generators(seeds, cpu.shape[0]), strict=True)]
        return torch.stack(out).to(images.device)

    def describe(self) -> dict[str, Any]:
        params = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]
        return {"kind": "image", "class": type(self).__name__, "target": self.target,
                "params": {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}}


@dataclasses.dataclass
class ImageNight(_ImageTranslator):
    """Day -> night in image space (see the module docstring); parameters in linear units."""

    exposure: float = 0.12
    gamma: float = 2.2
    tint: tuple[float, float, float] = (0.8, 0.9, 1.15)
    sky_gain: float = 0.35          # gain of the top row, rising linearly to 1 at the bottom
    headlight: float = 2.5          # extra gain at the bottom centre
    headlight_width: float = 0.3    # Gaussian radii as fractions of the width / height
    headlight_height: float = 0.45
    glare: tuple[float, float, float, float] = (0.3, 2.0, 0.1, 6.0)  # bloom (gain, px) x 2
    blur_sigma: float = 0.5
    shot_noise: float = 0.003       # variance per unit linear signal
    read_noise: float = 0.004       # std, linear
    target: str = "night"

    def one(self, image: Tensor, generator: torch.Generator) -> Tensor:
        _, height, width = image.shape
        linear = image.clamp(0.0, 1.0) ** self.gamma
        v = _rows(height)
        u = torch.linspace(-0.5, 0.5, width).view(1, 1, width)
        gain = self.sky_gain + (1.0 - self.sky_gain) * v
        gain = gain + self.headlight * torch.exp(-((u / self.headlight_width) ** 2)
                                                 - ((v - 1.0) / self.headlight_height) ** 2)
        linear = linear * gain * self.exposure * torch.tensor(self.tint).view(3, 1, 1)
        linear = blur(bloom(linear, self.glare, threshold=0.5 * self.exposure), self.blur_sigma)
        std = torch.sqrt(linear.clamp_min(0.0) * self.shot_noise + self.read_noise**2)
        linear = linear + std * torch.randn(linear.shape, generator=generator)
        return linear.clamp(0.0, 1.0) ** (1.0 / self.gamma)


@dataclasses.dataclass
class ImageRain(_ImageTranslator):
    """Day-clear -> day-rain in image space (see the module docstring)."""

    desaturation: float = 0.35
    contrast: float = 0.8
    brightness: float = 0.85
    haze: float = 0.2
    haze_color: tuple[float, float, float] = (0.55, 0.58, 0.63)
    horizon: float = 0.5            # row of the horizon as a fraction of the height
    reflection: float = 0.3         # wet-road mirror strength just below the horizon
    blur_sigma: float = 0.8
    droplets: bool = True
    streaks: int = 40
    target: str = "rain"

    def one(self, image: Tensor, generator: torch.Generator) -> Tensor:
        _, height, _ = image.shape
        gray = (image * torch.tensor(_LUMA).view(3, 1, 1)).sum(0, keepdim=True)
        img = torch.lerp(image, gray.expand_as(image), self.desaturation)
        img = (gray.mean() + self.contrast * (img - gray.mean())) * self.brightness
        img = torch.lerp(img, torch.tensor(self.haze_color).view(3, 1, 1).expand_as(img), self.haze)
        h0 = int(round(self.horizon * (height - 1)))
        if self.reflection > 0 and h0 < height - 1:
            below = torch.arange(h0 + 1, height)
            mirrored = blur(img, 1.0, 3.0)[:, (2 * h0 - below).clamp(0, height - 1)]
            amount = self.reflection * (1.0 - (below - h0).float() / (height - h0)).view(1, -1, 1)
            img = img.clone()
            img[:, h0 + 1:] = torch.lerp(img[:, h0 + 1:], mirrored, amount)
        img = blur(img, self.blur_sigma)
        if self.droplets:
            img = smear_droplets(img, generator)
        return rain_streaks(img, generator, self.streaks, 0.75)
