"""temporal_consistency_loss: zero for consistent depths, known values, gradients."""

from __future__ import annotations

import pytest
import torch

from md4all.losses.temporal import temporal_consistency_loss

H, W = 16, 24
K = torch.tensor([[[20.0, 0, (W - 1) / 2, 0], [0, 20.0, (H - 1) / 2, 0], [0, 0, 1, 0],
                   [0, 0, 0, 1]]], dtype=torch.float64)
INV_K = torch.linalg.inv(K)


def wall(z: float) -> torch.Tensor:
    return torch.full((1, 1, H, W), z, dtype=torch.float64)


def test_a_consistent_forward_move_costs_nothing() -> None:
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 2, 3] = 1.0  # key -> reference: the reference camera is 1 m behind
    assert float(temporal_consistency_loss(wall(9.0), wall(10.0), T, K, INV_K)) == pytest.approx(
        0.0, abs=1e-12)


def test_a_scaled_reference_gives_the_symmetric_relative_difference() -> None:
    T = torch.eye(4, dtype=torch.float64)[None]
    loss = temporal_consistency_loss(wall(5.0), wall(6.0), T, K, INV_K)
    assert float(loss) == pytest.approx(1.0 / 11.0, rel=1e-12)


def test_gradients_reach_both_depths() -> None:
    key, ref = wall(5.0).requires_grad_(), wall(6.0).requires_grad_()
    temporal_consistency_loss(key, ref, torch.eye(4, dtype=torch.float64)[None], K, INV_K).backward()
    assert key.grad.abs().sum() > 0 and ref.grad.abs().sum() > 0
    assert torch.autograd.gradcheck(
        lambda k, r: temporal_consistency_loss(k, r, torch.eye(4, dtype=torch.float64)[None], K,
                                               INV_K),
        (5.0 + torch.rand(1, 1, 4, 6, dtype=torch.float64, requires_grad=True),
         5.5 + torch.rand(1, 1, 4, 6, dtype=torch.float64, requires_grad=True)))
