"""GAN losses and the image pool of ForkGAN / CycleGAN training (spec B.4)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor


def lsgan_loss(outputs: Tensor | Sequence[Tensor], real: bool) -> Tensor:
    """Least-squares GAN loss: MSE of the discriminator map(s) to 1 (``real``) or 0.

    For a multi-scale discriminator (a list of maps) the per-scale MSEs are summed (the port).
    """
    if isinstance(outputs, Tensor):
        outputs = [outputs]
    target = 1.0 if real else 0.0
    return sum((F.mse_loss(o, torch.full_like(o, target)) for o in outputs),
               torch.zeros((), device=outputs[0].device))


def discriminator_loss(real_outputs: Tensor | Sequence[Tensor],
                       fake_outputs: Tensor | Sequence[Tensor]) -> Tensor:
    """``0.5 * (LSGAN(D(real), 1) + LSGAN(D(fake), 0))`` (``backward_D_basic``)."""
    return 0.5 * (lsgan_loss(real_outputs, True) + lsgan_loss(fake_outputs, False))


def domain_loss(logits: Tensor, domain_b: bool) -> Tensor:
    """BCE-with-logits of classifier logits ``[B,w]`` against the constant label A = 0 / B = 1."""
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, float(domain_b)))


def channel_mean_l1(a: Tensor, b: Tensor) -> Tensor:
    """ForkGAN's perceptual term: L1 between the channel means of two features ``[B,C,h,w]``."""
    return F.l1_loss(a.mean(dim=1), b.mean(dim=1))


class ImagePool:
    """A history of generated images that discriminators are trained on (Shrivastava et al.).

    While fewer than ``size`` images are stored, a query returns its images and stores them; then
    each image is, with probability 0.5, swapped for a random stored one (which it replaces).
    ``size = 0`` disables the pool. Draws use torch's global RNG (seeded by the entry point).
    """

    def __init__(self, size: int = 50) -> None:
        self.size = size
        self.images: list[Tensor] = []

    def __len__(self) -> int:
        return len(self.images)

    def query(self, images: Tensor) -> Tensor:
        """``[B,...]`` -> ``[B,...]`` (detached)."""
        images = images.detach()
        if self.size == 0:
            return images
        out = []
        for image in images:
            if len(self.images) < self.size:
                self.images.append(image.clone())
                out.append(image)
            elif torch.rand(()).item() < 0.5:
                index = int(torch.randint(len(self.images), ()).item())
                out.append(self.images[index].clone())
                self.images[index] = image.clone()
            else:
                out.append(image)
        return torch.stack(out)
