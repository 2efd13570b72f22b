"""SILog and bin-centre Chamfer (spec A.5): known values, masking, zero gradient where invalid."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.losses.supervised import (
    SupervisedLoss,
    bin_chamfer_loss,
    chamfer_1d,
    silog_loss,
    valid_depth_mask,
)

D = torch.float64


def _map(values, shape=(1, 1, 2, 2)) -> torch.Tensor:
    return torch.tensor(values, dtype=D).reshape(shape)


class TestSILog:
    def test_known_value(self):
        # valid g = ln(pred/gt) = [0.1, 0.3]: mean 0.2, unbiased var 0.02, D = 0.02 + 0.15 * 0.04
        gt = _map([1.0, 2.0, 0.0, 5.0])
        pred = _map([math.exp(0.1), 2 * math.exp(0.3), 9.0, 1.0])
        mask = _map([1, 1, 0, 0]).bool()
        assert silog_loss(pred, gt, mask).item() == pytest.approx(10 * math.sqrt(0.026), rel=1e-12)

    def test_global_scale_error_costs_sqrt_0_15(self):
        gt = _map([1.0, 2.0, 4.0, 8.0])
        loss = silog_loss(2 * gt, gt, gt > 0)
        assert loss.item() == pytest.approx(10 * math.sqrt(0.15) * math.log(2), rel=1e-12)

    def test_lambda_and_scale(self):
        gt = _map([1.0, 1.0, 1.0, 1.0])
        pred = _map([math.e, math.e, 1.0, 1.0])  # g = [1, 1, 0, 0]: var 1/3, mean 0.5
        value = silog_loss(pred, gt, gt > 0, variance_focus=0.5, scale=2.0).item()
        assert value == pytest.approx(2 * math.sqrt(1 / 3 + 0.5 * 0.25), rel=1e-12)

    def test_prediction_is_upsampled_to_the_gt(self):
        gt = torch.full((1, 1, 4, 6), 3.0, dtype=D)
        pred = torch.full((1, 1, 2, 3), 6.0, dtype=D)
        assert silog_loss(pred, gt, gt > 0).item() == pytest.approx(
            10 * math.sqrt(0.15) * math.log(2), rel=1e-12)

    def test_zero_gradient_and_no_nan_at_invalid_pixels(self):
        gen = torch.Generator().manual_seed(0)
        gt = torch.rand(2, 1, 5, 7, generator=gen, dtype=D) * 40 + 1
        gt[:, :, ::2] = 0.0  # no LiDAR point
        gt[0, 0, 1, 1] = 1e-4  # below min_depth
        pred = (torch.rand(2, 1, 5, 7, generator=gen, dtype=D) * 40 + 1)
        pred[gt <= 1e-3] = torch.tensor([0.0, -3.0, float("inf")], dtype=D).repeat(30)[
            : int((gt <= 1e-3).sum())]
        pred.requires_grad_(True)
        mask = valid_depth_mask(gt, 1e-3)
        silog_loss(pred, gt, mask).backward()
        assert torch.isfinite(pred.grad).all()
        assert torch.all(pred.grad[~mask] == 0)
        assert torch.all(pred.grad[mask] != 0)

    def test_no_valid_pixel_gives_zero(self):
        pred = torch.rand(1, 1, 3, 3, dtype=D, requires_grad=True)
        gt = torch.zeros(1, 1, 3, 3, dtype=D)
        loss = silog_loss(pred, gt, gt > 0)
        loss.backward()
        assert loss.item() == 0.0 and torch.all(pred.grad == 0)

    def test_single_pixel_uses_the_biased_variance(self):
        gt, pred = _map([2.0, 0, 0, 0]), _map([4.0, 1, 1, 1])
        assert silog_loss(pred, gt, gt > 0).item() == pytest.approx(
            10 * math.sqrt(0.15) * math.log(2), rel=1e-12)


class TestChamfer:
    def test_known_value(self):
        a, b = torch.tensor([0.0, 1.0], dtype=D), torch.tensor([0.5, 3.0], dtype=D)
        # a -> b: 0.25, 0.25 (mean 0.25); b -> a: 0.25, 4 (mean 2.125)
        assert chamfer_1d(a, b).item() == pytest.approx(2.375, rel=1e-12)

    def test_matches_brute_force(self):
        gen = torch.Generator().manual_seed(1)
        a = torch.rand(37, generator=gen, dtype=D) * 80
        b = torch.rand(501, generator=gen, dtype=D) * 80
        d = (a[:, None] - b[None]) ** 2
        assert chamfer_1d(a, b).item() == pytest.approx(
            (d.min(1).values.mean() + d.min(0).values.mean()).item(), rel=1e-12)

    def test_edge_points_beyond_the_other_set(self):
        a, b = torch.tensor([-5.0, 10.0], dtype=D), torch.tensor([0.0, 1.0, 2.0], dtype=D)
        d = (a[:, None] - b[None]) ** 2
        expected = d.min(1).values.mean() + d.min(0).values.mean()
        assert chamfer_1d(a, b).item() == pytest.approx(expected.item(), rel=1e-12)

    def test_bin_loss_uses_valid_pixels_and_skips_empty_images(self):
        edges = torch.tensor([[0.0, 2.0, 4.0], [0.0, 2.0, 4.0], [0.0, 1.0, 9.0]], dtype=D)
        gt = torch.zeros(3, 1, 2, 2, dtype=D)
        gt[0, 0, 0, 0], gt[0, 0, 1, 1] = 1.0, 3.0  # centres 1 and 3: distance 0
        gt[1, 0, 0, 0] = 2.0  # centres 1, 3 vs {2}: 1 + 1
        # image 2 has no valid pixel: skipped, not counted as 0
        gt_big = gt.clone()
        gt_big[0, 0, 0, 1] = 1e-4  # invalid (below min_depth): ignored
        mask = valid_depth_mask(gt_big, 1e-3)
        assert bin_chamfer_loss(edges, gt_big, mask).item() == pytest.approx(1.0, rel=1e-12)

    def test_gradient_reaches_the_edges_only_through_valid_gt(self):
        edges = torch.tensor([[0.0, 2.0, 4.0]], dtype=D, requires_grad=True)
        gt = torch.tensor([[[[2.0, 0.0]]]], dtype=D)
        bin_chamfer_loss(edges, gt, gt > 0).backward()
        assert torch.isfinite(edges.grad).all() and edges.grad.abs().sum() > 0


class TestSupervisedLoss:
    def test_total_is_silog_plus_weighted_chamfer(self):
        gen = torch.Generator().manual_seed(2)
        edges = torch.cumsum(torch.rand(2, 9, generator=gen, dtype=D) * 5, dim=1)
        depth = torch.rand(2, 1, 4, 6, generator=gen, dtype=D) * 20 + 1
        gt = torch.rand(2, 1, 8, 12, generator=gen, dtype=D) * 30 * (
            torch.rand(2, 1, 8, 12, generator=gen) < 0.3)
        out = SupervisedLoss()(edges, depth, gt)
        assert out["loss"].item() == pytest.approx(
            (out["silog"] + 0.1 * out["chamfer"]).item(), rel=1e-12)
        assert "chamfer" not in SupervisedLoss(chamfer_weight=0.0)(edges, depth, gt)

    def test_max_depth_cap(self):
        gt = _map([10.0, 100.0, 0.0, 20.0])
        assert valid_depth_mask(gt, 1e-3, 80.0).flatten().tolist() == [True, False, False, True]
        assert valid_depth_mask(gt, 1e-3, None).flatten().tolist() == [True, True, False, True]

    def test_bad_gt_shape(self):
        with pytest.raises(ValueError, match=r"\[B,1,H,W\]"):
            SupervisedLoss()(torch.zeros(1, 3), torch.ones(1, 1, 2, 2), torch.ones(1, 2, 2))
