"""Tests for md4all.losses.velocity.velocity_loss."""

from __future__ import annotations

import pytest
import torch

from md4all.losses.velocity import velocity_loss


def translations(*vectors: tuple[float, float, float]) -> torch.Tensor:
    """[B,4,4] poses with identity rotation and the given translations (float64)."""
    T = torch.eye(4, dtype=torch.float64).repeat(len(vectors), 1, 1)
    T[:, :3, 3] = torch.tensor(vectors, dtype=torch.float64)
    return T


class TestVelocityLoss:
    def test_known_value(self) -> None:
        pred = {
            -1: translations((3.0, 4.0, 0.0), (0.0, 0.0, 1.0)),
            1: translations((0.0, 0.0, 0.0), (1.0, 2.0, 2.0)),
        }
        gt = {
            -1: translations((0.0, 0.0, -4.0), (0.0, 0.0, -1.0)),
            1: translations((0.0, 0.0, 2.0), (0.0, 0.0, 1.0)),
        }
        # frame -1: |5-4|, |1-1| -> 0.5; frame +1: |0-2|, |3-1| -> 2; mean 1.25
        assert velocity_loss(pred, gt).item() == pytest.approx(1.25, rel=1e-12)

    def test_rotation_is_ignored(self) -> None:
        pred = translations((0.0, 0.0, 2.0))
        pred[0, :3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        assert velocity_loss({1: pred}, {1: translations((2.0, 0.0, 0.0))}).item() == 0.0

    def test_gradient_reaches_translation(self) -> None:
        pred = translations((0.6, 0.0, 0.8)).requires_grad_()
        velocity_loss({1: pred}, {1: translations((0.0, 0.0, 2.0))}).backward()
        # d|1 - 2| / dt = -t / |t|
        torch.testing.assert_close(
            pred.grad[0, :3, 3], torch.tensor([-0.6, 0.0, -0.8], dtype=torch.float64)
        )

    def test_missing_gt_frame(self) -> None:
        with pytest.raises(ValueError, match=r"lacks frame ids \[1\]"):
            velocity_loss({1: translations((1.0, 0.0, 0.0))}, {-1: translations((1.0, 0.0, 0.0))})

    def test_empty(self) -> None:
        with pytest.raises(ValueError, match="at least one"):
            velocity_loss({}, {})
