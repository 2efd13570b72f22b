"""Tests for md4all.losses.smoothness.edge_aware_smoothness."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.losses.smoothness import edge_aware_smoothness, normalize_disparity


def ramp(height: int, width: int, offset: float, slope: float) -> torch.Tensor:
    """Disparity ``offset + slope * x`` as [1,1,H,W] float64."""
    x = torch.arange(width, dtype=torch.float64)
    return (offset + slope * x).expand(1, 1, height, width).clone()


class TestEdgeAwareSmoothness:
    def test_ramp_on_flat_image(self) -> None:
        disp = ramp(4, 5, 1.0, 0.5)  # mean over x = 0..4 is 2, so |dx d*| = 0.5 / 2
        image = torch.full((1, 3, 4, 5), 0.3, dtype=torch.float64)
        assert edge_aware_smoothness(disp, image).item() == pytest.approx(0.25, rel=1e-12)

    def test_vertical_ramp_uses_y_term(self) -> None:
        disp = ramp(4, 5, 1.0, 0.5).transpose(2, 3).contiguous()  # [1,1,5,4]
        image = torch.zeros(1, 3, 5, 4, dtype=torch.float64)
        assert edge_aware_smoothness(disp, image).item() == pytest.approx(0.25, rel=1e-12)

    def test_image_edges_suppress_the_term(self) -> None:
        disp = ramp(4, 5, 1.0, 0.5)
        stripes = (torch.arange(5, dtype=torch.float64) % 2).expand(1, 3, 4, 5)
        # |dx I| = 1 between every pair of columns, so every x weight is exp(-1)
        assert edge_aware_smoothness(disp, stripes).item() == pytest.approx(
            0.25 * math.exp(-1), rel=1e-12
        )

    def test_scale_invariance(self) -> None:
        torch.manual_seed(0)
        disp = torch.rand(2, 1, 6, 7, dtype=torch.float64) + 0.1
        image = torch.rand(2, 3, 6, 7, dtype=torch.float64)
        torch.testing.assert_close(
            edge_aware_smoothness(17.0 * disp, image), edge_aware_smoothness(disp, image)
        )

    def test_mean_clamp(self) -> None:
        disp = torch.zeros(1, 1, 2, 2, dtype=torch.float64)
        disp[0, 0, 0, 0] = 4e-7  # mean 1e-7 is clamped to 1e-6
        torch.testing.assert_close(normalize_disparity(disp), disp / 1e-6)

    def test_gradcheck(self) -> None:
        torch.manual_seed(1)
        disp = (torch.rand(1, 1, 4, 5, dtype=torch.float64) + 0.1).requires_grad_()
        image = torch.rand(1, 3, 4, 5, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(edge_aware_smoothness, (disp, image))

    def test_shape_errors(self) -> None:
        with pytest.raises(ValueError, match=r"disp must be \[B,1,H,W\]"):
            edge_aware_smoothness(torch.ones(1, 2, 4, 4), torch.ones(1, 3, 4, 4))
        with pytest.raises(ValueError, match="matching disp"):
            edge_aware_smoothness(torch.ones(1, 1, 4, 4), torch.ones(1, 3, 4, 5))
