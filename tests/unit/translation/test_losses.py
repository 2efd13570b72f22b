"""GAN losses (known values) and the image pool."""

from __future__ import annotations

import pytest
import torch

from md4all.translation.losses import (
    ImagePool,
    channel_mean_l1,
    discriminator_loss,
    domain_loss,
    lsgan_loss,
)


def test_lsgan_sums_the_scales() -> None:
    a = torch.tensor([[0.5, 1.5]], dtype=torch.float64)
    b = torch.tensor([2.0], dtype=torch.float64)
    assert lsgan_loss(a, True).item() == pytest.approx(0.25)           # (0.25 + 0.25) / 2
    assert lsgan_loss([a, b], True).item() == pytest.approx(1.25)      # + (2 - 1)^2
    assert lsgan_loss([a, b], False).item() == pytest.approx(1.25 + 4.0)
    assert discriminator_loss(a, b).item() == pytest.approx(0.5 * (0.25 + 4.0))


def test_domain_and_perceptual_terms() -> None:
    zeros = torch.zeros(2, 3)
    assert domain_loss(zeros, True).item() == pytest.approx(torch.log(torch.tensor(2.0)).item())
    a = torch.ones(1, 4, 2, 2)
    b = torch.cat([torch.zeros(1, 2, 2, 2), torch.ones(1, 2, 2, 2)], dim=1)  # channel mean 0.5
    assert channel_mean_l1(a, b).item() == pytest.approx(0.5)


class TestImagePool:
    def test_fills_then_mixes_history(self) -> None:
        torch.manual_seed(0)
        pool = ImagePool(3)
        first = torch.arange(3.0).view(3, 1)
        assert torch.equal(pool.query(first), first) and len(pool) == 3
        new = torch.full((200, 1), 9.0)
        out = pool.query(new)
        old = (out != 9.0).sum().item()
        assert 1 <= old <= 3  # stored images came back, each at most once (then replaced)
        assert 60 < (out == 9.0).sum().item() < 200
        assert len(pool) == 3
        assert set(out.flatten().tolist()) <= {0.0, 1.0, 2.0, 9.0}

    def test_zero_size_passes_through_detached(self) -> None:
        x = torch.ones(2, 3, requires_grad=True)
        out = ImagePool(0).query(x)
        assert torch.equal(out, x) and not out.requires_grad
