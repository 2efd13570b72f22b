"""Tests for md4all.geometry.camera: intrinsics scaling, pixel grid, back-projection, projection."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from md4all.geometry.camera import backproject, pixel_grid, project, scale_intrinsics


def intrinsics(fx: float, fy: float, cx: float, cy: float, batch: int = 1) -> torch.Tensor:
    K = torch.eye(4, dtype=torch.float64)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = fx, fy, cx, cy
    return K.expand(batch, 4, 4).clone()


class TestScaleIntrinsics:
    def test_scaling_rows(self) -> None:
        K = np.eye(4)
        K[0, 0], K[1, 1], K[0, 2], K[1, 2] = 100.0, 110.0, 80.0, 45.0
        scaled = scale_intrinsics(K, 0.5, 0.25)
        assert scaled[0, 0] == 50.0 and scaled[0, 2] == 40.0
        assert scaled[1, 1] == 27.5 and scaled[1, 2] == 11.25
        assert scaled[2, 2] == 1.0 and K[0, 0] == 100.0  # input untouched

    def test_3x3(self) -> None:
        K = np.array([[10.0, 0.0, 4.0], [0.0, 20.0, 3.0], [0.0, 0.0, 1.0]])
        scaled = scale_intrinsics(K, 2.0, 0.5)
        np.testing.assert_array_equal(scaled, [[20.0, 0.0, 8.0], [0.0, 10.0, 1.5], [0.0, 0.0, 1.0]])


class TestPixelGrid:
    def test_values(self) -> None:
        grid = pixel_grid(2, 3, dtype=torch.float64)
        expected = torch.tensor(
            [[0, 1, 2, 0, 1, 2], [0, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1]], dtype=torch.float64
        )
        assert grid.shape == (1, 3, 6)
        assert grid.dtype == torch.float64
        torch.testing.assert_close(grid[0], expected)

    def test_bad_size(self) -> None:
        with pytest.raises(ValueError, match="positive size"):
            pixel_grid(0, 3)


class TestBackproject:
    def test_known_point(self) -> None:
        K = intrinsics(100.0, 50.0, 3.0, 1.0, batch=2)
        depth = torch.full((2, 1, 3, 5), 2.0, dtype=torch.float64)
        depth[1] = 4.0
        points = backproject(depth, torch.linalg.inv(K))
        assert points.shape == (2, 4, 15)
        # pixel (u=4, v=2) is column 2*5 + 4 = 14: X = d (u-cx)/fx, Y = d (v-cy)/fy, Z = d
        torch.testing.assert_close(
            points[0, :, 14], torch.tensor([2 * 1 / 100, 2 * 1 / 50, 2.0, 1.0], dtype=torch.float64)
        )
        torch.testing.assert_close(
            points[1, :, 14], torch.tensor([4 * 1 / 100, 4 * 1 / 50, 4.0, 1.0], dtype=torch.float64)
        )

    def test_shape_errors(self) -> None:
        K = intrinsics(1.0, 1.0, 0.0, 0.0)
        with pytest.raises(ValueError, match=r"depth must be \[B,1,H,W\]"):
            backproject(torch.ones(1, 2, 3, 3, dtype=torch.float64), K)
        with pytest.raises(ValueError, match="inv_K must be"):
            backproject(torch.ones(2, 1, 3, 3, dtype=torch.float64), K)


class TestProject:
    def test_round_trip_identity_pose(self) -> None:
        torch.manual_seed(0)
        K = intrinsics(7.0, 6.0, 3.2, 2.1, batch=2)
        depth = torch.rand(2, 1, 4, 6, dtype=torch.float64) * 10 + 0.5
        identity = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
        grid = project(backproject(depth, torch.linalg.inv(K)), K, identity, 4, 6, eps=0.0)
        xs = torch.arange(6, dtype=torch.float64) * 2 / 5 - 1
        ys = torch.arange(4, dtype=torch.float64) * 2 / 3 - 1
        assert grid.shape == (2, 4, 6, 2)
        torch.testing.assert_close(grid[..., 0], xs.expand(2, 4, 6))
        torch.testing.assert_close(grid[..., 1], ys[:, None].expand(2, 4, 6))

    def test_known_projection(self) -> None:
        K = intrinsics(10.0, 20.0, 4.0, 2.0)
        T = torch.eye(4, dtype=torch.float64)[None].clone()
        T[0, :3, 3] = torch.tensor([1.0, -0.5, 2.0])
        points = torch.ones(1, 4, 6, dtype=torch.float64)  # N = H*W = 2*3 points
        points[0, :, 0] = torch.tensor([0.0, 0.5, 2.0, 1.0])  # T moves it to (1, 0, 4)
        grid = project(points, K, T, 2, 3, eps=0.0)
        u, v = 10 * 1 / 4 + 4, 20 * 0 / 4 + 2  # pixel (6.5, 2) in a 3-wide, 2-high image
        expected = torch.tensor([2 * u / (3 - 1) - 1, 2 * v / (2 - 1) - 1], dtype=torch.float64)
        torch.testing.assert_close(grid[0, 0, 0], expected)

    def test_eps_guards_zero_depth(self) -> None:
        K = intrinsics(1.0, 1.0, 0.0, 0.0)
        points = torch.tensor(
            [[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]], dtype=torch.float64
        )
        grid = project(points, K, torch.eye(4, dtype=torch.float64)[None], 1, 2, eps=1e-7)
        assert torch.isfinite(grid).all()
        assert grid[0, 0, 0, 0] == pytest.approx(2 * 1e7 / (2 - 1) - 1)

    def test_count_mismatch(self) -> None:
        K = intrinsics(1.0, 1.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="expected H\\*W"):
            project(torch.ones(1, 4, 5, dtype=torch.float64), K, K, 2, 3)
